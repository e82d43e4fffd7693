"""Scenario: everything one experiment needs, loaded from YAML.

A scenario composes the config dataclasses of the parts it runs, each defined
beside its part: :class:`~lwr_safety.plant.RobotConfig` and
:class:`~lwr_safety.plant.ObstacleConfig` beside the plant, the blocks'
configs beside the blocks (``lwr_safety.systems``), the model error beside
:mod:`lwr_safety.model_error` and the simulator's section, which gives
Drake's own ``SimulatorConfig``, in :mod:`lwr_safety.simulator_config`.

A named scenario (``no_relaxation``, ``orientation_relaxation``,
``task_abort``, ``reflex``, ...) is a YAML file shipped in
``lwr_safety/scenarios``; a path to any YAML file works too. A YAML file
only needs the fields it changes: the others keep the dataclasses' defaults,
which are the paper's values (De Luca and Ferrajoli, IROS 2008, Sect. VI)
wherever the paper gives one. Drake's ``yaml_load_typed`` reads it, and
reads the ``field=value`` overrides over it in a second pass.

Every field is in SI units (m, rad, s, N, Nm, kg m^2, Pa); the comment beside
it says which, and its rules (length, sign, choices) sit beside it too.
Validation (:func:`validate_scenario`) refuses a bad scenario with a
:class:`ScenarioError` naming the field, the value and what is allowed.
"""

import dataclasses as dc
import os
from importlib import resources
from pathlib import Path

from pydrake.common.yaml import (
    yaml_dump,
    yaml_dump_typed,
    yaml_load_data,
    yaml_load_typed,
)

from lwr_safety.config_fields import ConfigError, checked, field_error, yaml_error
from lwr_safety.model_error import JUBIEN_COULOMB, JUBIEN_VISCOUS, ModelErrorConfig
from lwr_safety.plant import (
    NUM_JOINTS,
    PAPER_EFFORT_LIMITS,
    REFLECTED_INERTIA,
    ObstacleConfig,
    RobotConfig,
)
from lwr_safety.simulator_config import SimulatorConfig
from lwr_safety.systems.cartesian_trajectory import TrajectoryConfig
from lwr_safety.systems.collision_supervisor import SupervisorConfig
from lwr_safety.systems.contact_estimator import EstimatorConfig
from lwr_safety.systems.joint_sensing import (
    ENCODER_RESOLUTION_LINK_SIDE,
    ENCODER_RESOLUTION_MOTOR_SIDE,
    SensingConfig,
    sensing_needs_samples,
)
from lwr_safety.systems.momentum_observer import ObserverConfig
from lwr_safety.systems.task_space_controller import ControllerConfig

__all__ = [
    "ENCODER_RESOLUTION_LINK_SIDE",
    "ENCODER_RESOLUTION_MOTOR_SIDE",
    "JUBIEN_COULOMB",
    "JUBIEN_VISCOUS",
    "NUM_JOINTS",
    "PAPER_EFFORT_LIMITS",
    "REFLECTED_INERTIA",
    "ControllerConfig",
    "EstimatorConfig",
    "ModelErrorConfig",
    "ObserverConfig",
    "ObstacleConfig",
    "RobotConfig",
    "Scenario",
    "ScenarioError",
    "SensingConfig",
    "SimulatorConfig",
    "SupervisorConfig",
    "TrajectoryConfig",
    "apply_overrides",
    "as_scenario",
    "is_scenario_path",
    "load_scenario",
    "scenario_dir",
    "scenario_names",
    "scenario_to_yaml",
    "sensing_needs_samples",
    "validate_scenario",
]


@dc.dataclass
class Scenario:
    """One experiment: robot, obstacle, task, observer, controller, ..."""

    # Short name of the scenario (free text, used in file names and plots).
    name: str = "default"
    # One line saying what the scenario shows.
    description: str = ""
    robot: RobotConfig = dc.field(default_factory=RobotConfig)
    obstacle: ObstacleConfig = dc.field(default_factory=ObstacleConfig)
    trajectory: TrajectoryConfig = dc.field(default_factory=TrajectoryConfig)
    observer: ObserverConfig = dc.field(default_factory=ObserverConfig)
    controller: ControllerConfig = dc.field(default_factory=ControllerConfig)
    supervisor: SupervisorConfig = dc.field(default_factory=SupervisorConfig)
    estimator: EstimatorConfig = dc.field(default_factory=EstimatorConfig)
    simulator: SimulatorConfig = dc.field(default_factory=SimulatorConfig)
    sensing: SensingConfig = dc.field(default_factory=SensingConfig)
    model_error: ModelErrorConfig = dc.field(default_factory=ModelErrorConfig)

    def check(self, name: str = "") -> None:
        """The rules between sections: periods within the run, one sampled loop."""
        duration = self.simulator.duration
        for section in ("supervisor", "controller", "observer"):
            period = getattr(self, section).period
            if period > duration:
                raise field_error(
                    section,
                    "period",
                    f"must not exceed simulator.duration ({duration} s), got {period}",
                )
        controller, observer = self.controller.period, self.observer.period
        if observer > 0 and controller != observer:
            # The discrete observer integrates the torque of each period as
            # held at its start: a continuous controller's is not.
            raise field_error(
                "observer",
                "period",
                f"must be 0 or equal controller.period ({controller} s), the "
                "discrete observer needing the torque held over its period; got "
                f"{observer}",
            )
        option = self.sensing.sampled_option()
        if option is not None and not (controller > 0 and observer == controller):
            raise field_error(
                "sensing",
                option,
                "needs the sampled loop, controller.period = observer.period > 0 "
                f"(e.g. 1e-3, the LWR's 1 kHz); got controller.period "
                f"{controller}, observer.period {observer}",
            )


class ScenarioError(ConfigError):
    """A scenario that cannot be run: the message names the field."""


def validate_scenario(scenario: Scenario) -> Scenario:
    """A checked copy of ``scenario``: lengths, signs, choices, threshold order.

    The input is left as it is. Vectors given as tuples or numpy arrays are
    lists of floats in the copy.

    Raises:
        ScenarioError: naming the first bad field, its value and what is
            allowed.
    """
    if not isinstance(scenario, Scenario):
        raise ScenarioError(
            f"validate_scenario: expected a Scenario, got {scenario!r} "
            f"({type(scenario).__name__})"
        )
    try:
        return checked(scenario, joints=NUM_JOINTS)
    except ConfigError as e:
        raise ScenarioError(f"scenario {e}", e.field) from None


def scenario_dir() -> Path:
    """The folder of the named scenarios shipped in the package."""
    return Path(str(resources.files("lwr_safety") / "scenarios"))


def scenario_names() -> list[str]:
    """The names of the shipped scenarios, sorted."""
    return sorted(p.stem for p in scenario_dir().glob("*.yaml"))


def _load(text: str, defaults: Scenario) -> Scenario:
    """``defaults`` with the YAML ``text`` read over it (not yet validated)."""
    try:
        data = yaml_load_data(data=text) if text.strip() else None
    except Exception as e:  # noqa: BLE001 - Drake raises RuntimeError.
        raise ScenarioError(f"not valid YAML: {e}") from None
    try:
        return yaml_load_typed(
            schema=Scenario, data=text if data is not None else "{}", defaults=defaults
        )
    except Exception as e:  # noqa: BLE001 - any refusal of Drake's loader.
        error = yaml_error(Scenario, data, joints=NUM_JOINTS)
        if error is None:
            raise ScenarioError(str(e)) from None
        raise ScenarioError(f"scenario {error}", error.field) from None


def _parse(text: str, source: str, defaults: Scenario) -> Scenario:
    """:func:`_load`, its errors naming ``source`` (a file, a scenario)."""
    try:
        return _load(text, defaults)
    except ScenarioError as e:
        raise ScenarioError(f"{source}: {e}", e.field) from None


def is_scenario_path(name_or_path) -> bool:
    """Whether ``name_or_path`` is taken as a path rather than a shipped name.

    A ``pathlib.Path`` (any ``os.PathLike``) is a path; text is a path when
    it contains a folder separator or ends in ``.yaml`` or ``.yml``. Any
    other text is a shipped scenario's name, whatever files the current
    folder holds: ``task_abort`` is the shipped scenario even beside a
    ``task_abort/`` result folder, and ``./task_abort.yaml`` is the file.
    """
    if isinstance(name_or_path, os.PathLike):
        return True
    text = str(name_or_path)
    separators = [os.sep] + ([os.altsep] if os.altsep else [])
    return any(s in text for s in separators) or text.endswith((".yaml", ".yml"))


def load_scenario(name_or_path: str | os.PathLike = "no_relaxation") -> Scenario:
    """Loads a shipped scenario by name, or a YAML file by path.

    A YAML file holds only the fields it changes; the others keep the
    defaults of the dataclasses (the paper's values). To vary a named
    scenario, copy its file (``lwr-safety list`` shows where they are) or
    use :func:`apply_overrides`.

    Names and paths never shadow each other (:func:`is_scenario_path`): a
    ``Path``, or text with a folder separator or ending in ``.yaml``/``.yml``,
    is a file; other text is a shipped name. To load a local file named
    like a shipped scenario, write it as a path (``./task_abort.yaml``).

    Args:
        name_or_path: a name from :func:`scenario_names`, or a path to a
            YAML file (text or ``os.PathLike``).

    Returns:
        The validated scenario.

    Raises:
        ScenarioError: an argument that is neither text nor a path, an
            unknown name, a missing file, or an invalid field.
    """
    if not isinstance(name_or_path, (str, os.PathLike)):
        raise ScenarioError(
            "load_scenario: name_or_path must be a shipped scenario's name or "
            f"a path to a YAML file, got {name_or_path!r} "
            f"({type(name_or_path).__name__})"
        )
    if is_scenario_path(name_or_path):
        path = Path(name_or_path)
        if not path.is_file():
            what = "is a folder" if path.is_dir() else "not found"
            raise ScenarioError(f"scenario file {what}: {path}")
        try:
            text = path.read_text()
        except (OSError, UnicodeDecodeError) as e:
            reason = getattr(e, "strerror", None) or str(e)
            raise ScenarioError(
                f"scenario file {path}: cannot read: {reason}"
            ) from None
        source = str(path)
    else:
        name = str(name_or_path)
        candidate = scenario_dir() / f"{name}.yaml"
        if not name or not candidate.is_file():
            local = Path(name) if name else None
            hint = (
                f"; the file '{name}' here is read as a path when written ./{name}"
                if local is not None and local.is_file()
                else ""
            )
            raise ScenarioError(
                f"unknown scenario {name!r}; shipped scenarios: "
                f"{', '.join(scenario_names())} (or give a path to a .yaml "
                f"file){hint}"
            )
        text = candidate.read_text()
        source = f"scenario {name!r}"
    scenario = _parse(text, source, Scenario())
    try:
        return validate_scenario(scenario)
    except ScenarioError as e:
        raise ScenarioError(f"{source}: {e}", e.field) from None


def as_scenario(scenario, argument: str = "scenario") -> Scenario:
    """``scenario`` as a validated :class:`Scenario`.

    Args:
        scenario: a :class:`Scenario` (a validated copy is returned), a
            shipped scenario's name or a path to a YAML file
            (:func:`load_scenario`).
        argument: the argument's name, for the error message.

    Raises:
        ScenarioError: anything else (naming ``argument``, the value and
            what is allowed), or an invalid scenario.
    """
    if isinstance(scenario, Scenario):
        return validate_scenario(scenario)
    if isinstance(scenario, (str, os.PathLike)):
        return load_scenario(scenario)
    raise ScenarioError(
        f"{argument} must be a Scenario, a shipped scenario's name or a path to "
        f"a YAML file, got {scenario!r} ({type(scenario).__name__})"
    )


def _merged(old, new):
    """``new`` over ``old``: mappings merged key by key, anything else replaced."""
    if isinstance(old, dict) and isinstance(new, dict):
        return {**old, **{k: _merged(old.get(k), v) for k, v in new.items()}}
    return new


def apply_overrides(scenario: Scenario, overrides: list[str]) -> Scenario:
    """Returns a copy of ``scenario`` with ``field=value`` overrides applied.

    Each override is a dotted field name and a YAML value, e.g.
    ``supervisor.r_relax=3`` or ``observer.K_I=[50,50,50,50,50,50,50]``; a
    later override of the same field wins. They make one YAML document, read
    over ``scenario`` by a second ``yaml_load_typed`` pass.

    Raises:
        ScenarioError: a malformed override or an invalid resulting field,
            naming the override that set the field.
    """
    document, owners = {}, {}
    for item in overrides:
        if not isinstance(item, str) or "=" not in item:
            raise ScenarioError(
                f"override {item!r}: expected FIELD=VALUE, e.g. supervisor.r_relax=3"
            )
        key, text = (part.strip() for part in item.split("=", 1))
        *sections, last = key.split(".")
        if not all([*sections, last]):
            raise ScenarioError(f"override {item!r}: empty field name")
        try:
            value = yaml_load_data(data=text or "null")
        except Exception as e:  # noqa: BLE001 - Drake raises RuntimeError.
            raise ScenarioError(f"override {item!r}: not valid YAML: {e}") from None
        node = document
        for part in sections:
            if not isinstance(node.get(part), dict):
                node[part] = {}
            node = node[part]
        node[last] = _merged(node.get(last), value)
        owners[key] = item
    try:
        return validate_scenario(_load(yaml_dump(document), scenario))
    except ScenarioError as e:
        for key, item in reversed(owners.items()):
            if f"{e.field}.".startswith(f"{key}.") or (
                e.field and key.startswith(f"{e.field}.")
            ):
                raise ScenarioError(f"override {item!r}: {e}", e.field) from None
        raise


def scenario_to_yaml(scenario: Scenario) -> str:
    """Serialises a scenario to YAML text that :func:`load_scenario` reads."""
    return yaml_dump_typed(scenario)
