"""Scenario loading and validation: each bad input gives one clear message."""

import subprocess
import sys
import textwrap

import pytest

from lwr_safety.scenario import (
    Scenario,
    ScenarioError,
    apply_overrides,
    load_scenario,
    scenario_names,
    scenario_to_yaml,
)

pytestmark = pytest.mark.unit

PAPER_SCENARIOS = ["no_relaxation", "orientation_relaxation", "task_abort"]


@pytest.mark.parametrize("name", PAPER_SCENARIOS + ["reflex"])
def test_named_scenarios_ship_and_load(name):
    assert name in scenario_names()
    scenario = load_scenario(name)
    assert scenario.name == name


def test_paper_thresholds_in_named_scenarios():
    assert load_scenario("no_relaxation").supervisor.r_relax is None
    assert load_scenario("no_relaxation").supervisor.r_abort is None
    assert load_scenario("orientation_relaxation").supervisor.r_relax == 3.0
    assert load_scenario("orientation_relaxation").supervisor.r_abort is None
    abort = load_scenario("task_abort").supervisor
    assert (abort.r_relax, abort.r_abort) == (3.0, 4.0)
    assert load_scenario("reflex").supervisor.strategy == "reflex"


def test_defaults_are_the_papers_gains():
    s = Scenario()
    assert s.observer.K_I == [100.0] * 7
    assert s.controller.K_R0 == [50.0] * 7
    assert s.controller.K_V0 == [25, 20, 15, 10, 7.5, 6.5, 5]
    assert s.controller.K_V == [2 * k for k in s.controller.K_V0]
    assert s.controller.K_R == [150.0] * 7
    assert s.controller.K_P == [170.0] * 6 and s.controller.K_D == [20.0] * 6
    assert s.supervisor.r_low == [0.01 * t for t in s.robot.effort_limits]
    assert s.trajectory.length == 0.89 and s.trajectory.duration == 0.9
    assert s.obstacle.radius == 0.04


def _write(tmp_path, text):
    path = tmp_path / "s.yaml"
    path.write_text(textwrap.dedent(text))
    return path


def test_yaml_file_overrides_only_its_fields(tmp_path):
    path = _write(
        tmp_path,
        "supervisor: {r_relax: 5.0}\nobserver: {K_I: [50, 50, 50, 50, 50, 50, 50]}\n",
    )
    s = load_scenario(path)
    assert s.supervisor.r_relax == 5.0
    assert s.observer.K_I == [50.0] * 7
    assert s.controller.K_P == [170.0] * 6


def test_round_trip_through_yaml(tmp_path):
    s = apply_overrides(
        load_scenario("task_abort"), ["obstacle.position=[0.1, 0.2, 0.3]"]
    )
    path = tmp_path / "dump.yaml"
    path.write_text(scenario_to_yaml(s))
    assert load_scenario(path) == s


BAD = [
    # (YAML text, words the message must contain)
    ("observer: {K_I: hello}", ["observer.K_I", "list of numbers", "hello"]),
    ("observer: {K_I: [1, 2, 3]}", ["observer.K_I", "7 values", "3"]),
    ("robot: {q0: [0, 0, 0]}", ["robot.q0", "7 values"]),
    (
        "controller: {K_P: [170, 170, 170, 170, 170, -1]}",
        ["controller.K_P", "> 0", "-1"],
    ),
    ("controller: {K_V0: [1, 1, 1, 1, 1, 1, 0]}", ["controller.K_V0", "> 0"]),
    ("supervisor: {period: -0.001}", ["supervisor.period", "> 0", "-0.001"]),
    ("simulator: {logging_period: 0}", ["simulator.logging_period", "> 0"]),
    ("supervisor: {r_relax: 1.5}", ["supervisor.r_relax", "exceed every r_low", "1.5"]),
    (
        "supervisor: {r_relax: 3, r_abort: 2.5}",
        ["supervisor.r_abort", "exceed r_relax", "2.5"],
    ),
    ("supervisor: {r_abort: 1.0}", ["supervisor.r_abort", "exceed every r_low"]),
    ("supervisor: {strategy: panic}", ["supervisor.strategy", "panic", "redundancy"]),
    (
        "simulator: {integrator: euler}",
        ["simulator.integrator", "euler", "runge_kutta3"],
    ),
    ("simulator: {duration: fast}", ["simulator.duration", "a number", "fast"]),
    ("obstacle: {enabled: 3}", ["obstacle.enabled", "true or false"]),
    ("obstacle: {colour: red}", ["obstacle.colour", "unknown", "position"]),
    ("robots: {}", ["robots", "unknown", "robot"]),
    ("trajectory: {ramp_fraction: 0.7}", ["trajectory.ramp_fraction", "0.5"]),
    ("trajectory: {direction: [0, 0, 0]}", ["trajectory.direction", "nonzero"]),
    ("obstacle: {position: [0, .nan, 0]}", ["obstacle.position", "finite"]),
    ("trajectory: {start: [1, 2]}", ["trajectory.start", "0 or 3 values", "2"]),
    ("trajectory: {ramp_fraction: .nan}", ["trajectory.ramp_fraction", "finite"]),
    ("sensing: {seed: 1.5}", ["sensing.seed", "an integer", "1.5"]),
    ("sensing: {seed: -1}", ["sensing.seed", ">= 0", "-1"]),
    ("sensing: {velocity: numeric}", ["sensing.velocity", "'numeric'", "true"]),
    ("supervisor: {r_relax: hello}", ["supervisor.r_relax", "a number or null"]),
    ("simulator: {duration: null}", ["simulator.duration", "null is not allowed"]),
    ("observer: null", ["'observer'", "null is not allowed", "mapping of fields"]),
    ("observer: 3", ["'observer'", "mapping of fields", "3"]),
    ("name: [1]", ["'name'", "a string"]),
    # Kinds that Drake's loader would convert rather than refuse.
    ("observer: {K_I: '5555555'}", ["observer.K_I", "list of numbers", "5555555"]),
    ("observer: {K_I: {a: 1}}", ["observer.K_I", "list of numbers", "'a'"]),
    ("observer: {K_I: [1, 1, 1, 1, 1, 1, x]}", ["observer.K_I", "list of numbers"]),
    ("estimator: {enabled: 'true'}", ["estimator.enabled", "true or false"]),
    ("sensing: {seed: 1.0}", ["sensing.seed", "an integer", "1.0"]),
    ("name: 3", ["'name'", "a string", "3"]),
    ("[1, 2]", ["<top>", "mapping of fields"]),
    (
        "observer: {K_I: 50}",
        ["observer.K_I", "7 values", "got 50", "[50, 50, 50, 50, 50, 50, 50]"],
    ),
    ("observer: {period: 0.001}", ["observer.period", "controller.period (0.0 s)"]),
    (
        "simulator: {logging_period: 2}",
        ["simulator.logging_period", "simulator.duration (1.1 s)", "2"],
    ),
    (
        "sensing: {torque_delay: true}",
        ["sensing.torque_delay", "sampled loop", "controller.period 0.0"],
    ),
]


@pytest.mark.parametrize("text,words", BAD, ids=[b[0] for b in BAD])
def test_bad_yaml_is_refused_with_a_clear_message(tmp_path, text, words):
    with pytest.raises(ScenarioError) as info:
        load_scenario(_write(tmp_path, text))
    message = str(info.value)
    assert "\n" not in message
    for word in words:
        assert word in message, message


@pytest.mark.parametrize(
    "override,words",
    [
        ("supervisor.r_relax", ["FIELD=VALUE"]),
        ("supervisor.r_relax=0.5", ["supervisor.r_relax", "r_low"]),
        ("observer.K_I=[1,2]", ["observer.K_I", "7 values"]),
        ("nothing.here=1", ["nothing", "unknown"]),
    ],
)
def test_bad_override_is_refused(override, words):
    with pytest.raises(ScenarioError) as info:
        apply_overrides(load_scenario("no_relaxation"), [override])
    for word in words:
        assert word in str(info.value)


def test_exponent_without_dot_is_a_number(tmp_path):
    # YAML 1.1 reads 1e-5 as text; it must still be accepted as a number.
    s = apply_overrides(load_scenario("no_relaxation"), ["simulator.accuracy=1e-5"])
    assert s.simulator.accuracy == 1e-5
    path = _write(
        tmp_path,
        "simulator: {accuracy: 1e-6}\n"
        "observer: {K_I: [1e2, 1e2, 1e2, 1e2, 1e2, 1e2, 1e2]}\n",
    )
    s = load_scenario(path)
    assert s.simulator.accuracy == 1e-6 and s.observer.K_I == [100.0] * 7


def test_override_applies_and_keeps_the_rest():
    base = load_scenario("orientation_relaxation")
    s = apply_overrides(
        base, ["supervisor.r_abort=6", "controller.K_R0=[10,10,10,10,10,10,10]"]
    )
    assert s.supervisor.r_abort == 6.0 and s.supervisor.r_relax == 3.0
    assert s.controller.K_R0 == [10.0] * 7
    assert base.supervisor.r_abort is None  # the input is not modified


def test_unknown_name_and_missing_file():
    with pytest.raises(ScenarioError, match="unknown scenario 'nope'.*no_relaxation"):
        load_scenario("nope")
    with pytest.raises(ScenarioError, match="not found"):
        load_scenario("/nonexistent/file.yaml")


def test_installed_package_finds_models_and_scenarios(tmp_path):
    """From another folder, the package (as installed) finds its data files."""
    code = textwrap.dedent(
        """
        import lwr_safety
        from lwr_safety.plant import arm_model_path, make_arm_plant
        from lwr_safety.scenario import load_scenario, scenario_names
        assert arm_model_path().is_file(), arm_model_path()
        assert {"no_relaxation", "task_abort"} <= set(scenario_names())
        load_scenario("task_abort")
        assert make_arm_plant().num_positions() == 7
        from lwr_safety.dynamics import coriolis_transpose_evaluator
        assert coriolis_transpose_evaluator(make_arm_plant()).backend == "compiled"
        print(lwr_safety.__file__)
        """
    )
    out = subprocess.run(
        [sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True
    )
    assert out.returncode == 0, out.stderr


def test_python_api_values_of_the_wrong_type_are_refused():
    import numpy as np

    from lwr_safety.scenario import validate_scenario

    s = load_scenario("no_relaxation")
    s.observer.K_I = np.full(7, 50.0)  # a numpy array is fine: made a list
    assert validate_scenario(s).observer.K_I == [50.0] * 7
    assert isinstance(s.observer.K_I, np.ndarray)  # in the copy only
    for path, value, words in [
        (("observer", "K_I"), 50.0, ["observer.K_I", "list of numbers"]),
        (("simulator", "duration"), "1.0", ["simulator.duration", "a number"]),
        (("obstacle", "enabled"), "no", ["obstacle.enabled", "true or false"]),
        (("supervisor", "r_low"), [2, 2, "x", 1, 1, 1, 1], ["supervisor.r_low"]),
    ]:
        s = load_scenario("no_relaxation")
        setattr(getattr(s, path[0]), path[1], value)
        with pytest.raises(ScenarioError) as info:
            validate_scenario(s)
        for word in words:
            assert word in str(info.value)


def test_integrator_without_error_control_is_refused():
    with pytest.raises(ScenarioError, match="runge_kutta2"):
        apply_overrides(
            load_scenario("no_relaxation"), ["simulator.integrator=runge_kutta2"]
        )


def test_supervisor_period_longer_than_the_run_is_refused():
    with pytest.raises(ScenarioError, match="supervisor.period"):
        apply_overrides(load_scenario("no_relaxation"), ["supervisor.period=2"])


def test_a_local_file_or_folder_never_shadows_a_shipped_name(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "task_abort").mkdir()  # a result folder, as reproduce writes
    (tmp_path / "no_relaxation").write_text("supervisor: {r_relax: 9}\n")
    assert load_scenario("task_abort").supervisor.r_abort == 4.0
    assert load_scenario("no_relaxation").supervisor.r_relax is None
    # Written as a path, the local file is read.
    (tmp_path / "task_abort.yaml").write_text("supervisor: {r_relax: 9}\n")
    assert load_scenario("task_abort.yaml").supervisor.r_relax == 9.0
    assert load_scenario("./no_relaxation").supervisor.r_relax == 9.0
    from pathlib import Path

    with pytest.raises(ScenarioError, match="scenario file is a folder: task_abort"):
        load_scenario(Path("task_abort"))


def test_an_unknown_name_beside_a_local_file_says_how_to_read_it(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "mine").write_text("{}")
    with pytest.raises(ScenarioError, match=r"unknown scenario 'mine'.*\./mine"):
        load_scenario("mine")


@pytest.mark.parametrize("bad", [3, None, ["no_relaxation"]])
def test_load_scenario_refuses_what_is_neither_name_nor_path(bad):
    with pytest.raises(ScenarioError, match="name_or_path must be"):
        load_scenario(bad)


def test_an_invalid_file_is_named_in_the_error(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text("observer: {K_I: [1, 2]}\n")
    with pytest.raises(ScenarioError, match=r"bad\.yaml: scenario field 'observer"):
        load_scenario(path)


def test_a_scalar_for_a_vector_says_what_to_write_and_that_works():
    base = load_scenario("no_relaxation")
    with pytest.raises(ScenarioError) as info:
        apply_overrides(base, ["observer.K_I=1e6"])
    message = str(info.value)
    assert message.startswith("override 'observer.K_I=1e6': ")
    assert "7 values" in message
    hint = message.split("write ")[-1]
    assert hint == "[1e6, 1e6, 1e6, 1e6, 1e6, 1e6, 1e6]"
    assert apply_overrides(base, [f"observer.K_I={hint}"]).observer.K_I == [1e6] * 7


def test_overrides_are_one_pass_over_the_scenario():
    base = load_scenario("task_abort")
    s = apply_overrides(
        base,
        [
            "supervisor.r_abort=6",
            "observer={period: 1e-3}",
            "observer.friction=true",
            "controller.period=1e-3",
            "supervisor.r_abort=7",  # a later override of a field wins
            "supervisor.r_relax=",  # an empty value is null
        ],
    )
    assert s.supervisor.r_abort == 7.0 and s.supervisor.r_relax is None
    assert s.observer.period == 1e-3 and s.observer.friction
    assert s.observer.K_I == base.observer.K_I  # the section's other fields stay
    assert s.controller.period == 1e-3
    assert (base.supervisor.r_abort, base.observer.period) == (4.0, 0.0)


@pytest.mark.parametrize(
    "overrides, owner",
    [
        (["supervisor.r_relax=3", "supervisor.r_abort=2"], "supervisor.r_abort=2"),
        (["simulator.duration=0.5", "observer.K_I=[1,2]"], "observer.K_I=[1,2]"),
        (["observer={K_I: 3}"], "observer={K_I: 3}"),
        (["nothing.here=1"], "nothing.here=1"),
    ],
)
def test_an_override_error_names_the_override(overrides, owner):
    with pytest.raises(ScenarioError) as info:
        apply_overrides(load_scenario("no_relaxation"), overrides)
    assert str(info.value).startswith(f"override {owner!r}: scenario field ")


def test_validation_returns_a_normalised_copy_and_leaves_its_input():
    import copy

    import numpy as np

    from lwr_safety.scenario import validate_scenario

    s = load_scenario("no_relaxation")
    s.robot.q0 = np.array(s.robot.q0)
    s.trajectory.direction = (1, 0, 0)
    s.simulator.duration = np.float64(0.5)
    s.sensing.seed = np.int64(3)
    s.obstacle.enabled = np.bool_(False)
    before = copy.deepcopy(s)
    checked = validate_scenario(s)
    assert checked is not s and checked.robot is not s.robot
    assert checked.robot.q0 == list(before.robot.q0)
    assert checked.trajectory.direction == [1.0, 0.0, 0.0]
    assert type(checked.simulator.duration) is float
    assert type(checked.sensing.seed) is int and checked.sensing.seed == 3
    assert checked.obstacle.enabled is False
    # The input holds what it held.
    assert isinstance(s.robot.q0, np.ndarray)
    assert (s.robot.q0 == before.robot.q0).all()
    assert s.trajectory.direction == (1, 0, 0)
    assert type(s.sensing.seed) is np.int64
    # The copy shares no list with the input.
    checked.supervisor.r_low[0] = 99.0
    assert s.supervisor.r_low[0] == before.supervisor.r_low[0]


def test_every_default_field_reads_back_through_drakes_loader(tmp_path):
    # Every section's field types are types (not postponed annotations),
    # which yaml_load_typed needs; a changed value in each section reads back.
    s = apply_overrides(
        Scenario(),
        [
            "robot.v0=[0, 0, 0, 0, 0, 0, 0.1]",
            "obstacle.radius=0.05",
            "trajectory.start=[0.1, 0.2, 0.3]",
            "observer.friction=true",
            "controller.saturate=false",
            "supervisor.r_relax=3",
            "estimator.spacing=0.02",
            "simulator.integrator=radau3",
            "sensing.encoder_resolution=1e-5",
            "model_error.seed=4",
        ],
    )
    path = tmp_path / "all.yaml"
    path.write_text(scenario_to_yaml(s))
    loaded = load_scenario(path)
    assert loaded == s and loaded != Scenario()


def test_each_rule_kind_of_a_field_is_checked_with_its_name():
    import dataclasses as dc

    from lwr_safety.config_fields import (
        PER_JOINT,
        ConfigError,
        checked,
        field,
        get_field,
    )

    @dc.dataclass
    class Inner:
        gains: list[float] = field([1.0, 2.0], length=PER_JOINT, positive=True)
        offset: list[float] = field([], length=(0, 3))
        mode: str = field("a", choices=("a", "b"))
        rate: float = field(0.0, nonnegative=True)
        scale: float = 1.0

    @dc.dataclass
    class Outer:
        inner: Inner = dc.field(default_factory=Inner)

    assert checked(Outer(), joints=2) == Outer()
    assert get_field(Outer(), "inner.mode") == "a"
    assert get_field(Outer(), "inner.nothing") is None
    for name, value, words in [
        ("gains", [1.0, 2.0, 3.0], ["expected 2 values", "got 3"]),
        ("gains", [1.0, 0.0], ["every value must be > 0"]),
        ("offset", [1.0], ["expected 0 or 3 values"]),
        ("mode", "c", ["'c' is not one of a, b"]),
        ("rate", -1.0, ["must be >= 0", "-1.0"]),
        ("scale", float("inf"), ["must be finite"]),
        ("scale", "1", ["expected a number", "'1'"]),
        ("mode", 1, ["expected a string"]),
    ]:
        bad = Outer(inner=dc.replace(Inner(), **{name: value}))
        with pytest.raises(ConfigError) as info:
            checked(bad, "outer", joints=2)
        assert info.value.field == f"outer.inner.{name}"
        for word in [f"field 'outer.inner.{name}'", *words]:
            assert word in str(info.value), str(info.value)
    # Without the joint count, a per-joint vector's length is not checked.
    assert checked(Outer(inner=Inner(gains=[1.0] * 5))).inner.gains == [1.0] * 5


def test_the_simulator_section_is_drakes_simulator_config():
    from pydrake.systems.analysis import (
        ApplySimulatorConfig,
        ExtractSimulatorConfig,
        Simulator,
    )
    from pydrake.systems.primitives import ConstantVectorSource

    s = apply_overrides(
        Scenario(),
        [
            "simulator.integrator=radau3",
            "simulator.accuracy=1e-5",
            "simulator.max_step=2e-3",
        ],
    )
    simulator = Simulator(ConstantVectorSource([1.0]))
    ApplySimulatorConfig(s.simulator.drake_config(), simulator)
    # What Drake reads back from the integrator it made.
    extracted = ExtractSimulatorConfig(simulator)
    assert extracted.integration_scheme == "radau3"
    assert extracted.max_step_size == 2e-3
    assert extracted.accuracy == 1e-5
    assert extracted.use_error_control
