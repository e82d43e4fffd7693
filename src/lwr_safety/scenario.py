"""Scenario: everything one experiment needs, loaded from YAML.

A scenario composes the config dataclasses of its parts, each defined beside
its part with every field's SI unit and rules. A named scenario
(``no_relaxation``, ``task_abort``, ``reflex``, ...) is a YAML file shipped in
``lwr_safety/scenarios``; any YAML path works too. A file holds only the
fields it changes; the defaults are the paper's values (De Luca and Ferrajoli,
IROS 2008, Sect. VI) wherever it gives one. Drake's ``yaml_load_typed`` reads
the file, then any ``field=value`` overrides; a bad field is refused with a
:class:`ScenarioError` naming it, its value and what is allowed.
"""

import contextlib
import dataclasses as dc
import os
from importlib import resources
from pathlib import Path

from pydrake.common import yaml

from lwr_safety.config_fields import ConfigError, checked, field_error, load_typed

# The configs live beside their parts; "X as X" also exports a name from here.
from lwr_safety.model_error import JUBIEN_COULOMB as JUBIEN_COULOMB
from lwr_safety.model_error import JUBIEN_VISCOUS as JUBIEN_VISCOUS
from lwr_safety.model_error import ModelErrorConfig
from lwr_safety.plant import NUM_JOINTS as NUM_JOINTS
from lwr_safety.plant import PAPER_EFFORT_LIMITS as PAPER_EFFORT_LIMITS
from lwr_safety.plant import REFLECTED_INERTIA as REFLECTED_INERTIA
from lwr_safety.plant import ObstacleConfig, RobotConfig
from lwr_safety.simulator_config import SimulatorConfig
from lwr_safety.systems.cartesian_trajectory import TrajectoryConfig
from lwr_safety.systems.collision_supervisor import SupervisorConfig
from lwr_safety.systems.contact_estimator import EstimatorConfig
from lwr_safety.systems.joint_sensing import (
    ENCODER_RESOLUTION_LINK_SIDE as ENCODER_RESOLUTION_LINK_SIDE,
)
from lwr_safety.systems.joint_sensing import (
    ENCODER_RESOLUTION_MOTOR_SIDE as ENCODER_RESOLUTION_MOTOR_SIDE,
)
from lwr_safety.systems.joint_sensing import SensingConfig
from lwr_safety.systems.joint_sensing import (
    sensing_needs_samples as sensing_needs_samples,
)
from lwr_safety.systems.momentum_observer import ObserverConfig
from lwr_safety.systems.task_space_controller import ControllerConfig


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
        """The rules between sections.

        Periods within the run, one sampled loop, a momentum lag term at the
        velocity's sampling period, the estimator's dynamic thresholds only
        with the supervisor's.
        """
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
        if self.observer.torque_delay and not self.sensing.torque_delay:
            raise field_error(
                "observer",
                "torque_delay",
                "aligns the observer with late actuators: it needs "
                "sensing.torque_delay = true, got false",
            )
        if self.observer.torque_delay and observer == 0:
            raise field_error(
                "observer",
                "torque_delay",
                "needs the sampled observer (observer.period > 0, e.g. 1e-3); "
                "got observer.period 0",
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
        sup = self.supervisor
        predicts = (
            "momentum_lag_compensation"
            if sup.momentum_lag_compensation
            else "threshold_momentum_lag_gain > 0"
            if any(k > 0 for k in sup.threshold_momentum_lag_gain)
            else None
        )
        if (
            sup.threshold == "dynamic"
            and predicts
            and self.sensing.velocity == "differentiated"
            and sup.period != controller
        ):
            # The prediction replays the velocity's measurement sample by
            # sample.
            raise field_error(
                "supervisor",
                "period",
                "must equal controller.period, the differentiated velocity's "
                f"sampling period ({controller} s), for {predicts}; got "
                f"{sup.period}",
            )
        if sup.momentum_lag_compensation and self.sensing.velocity != "differentiated":
            raise field_error(
                "supervisor",
                "momentum_lag_compensation",
                "cancels the lag of a differentiated velocity: it needs "
                "sensing.velocity = differentiated, got sensing.velocity "
                f"{self.sensing.velocity!r} (a velocity with no lag)",
            )
        shaped = sup.residual_options()
        if self.estimator.dynamic_threshold and shaped:
            # Those thresholds are made for the shaped residual; the
            # estimator fits the observer's.
            raise field_error(
                "estimator",
                "dynamic_threshold",
                "takes thresholds made for the residual the supervisor "
                f"compares, which supervisor.{shaped[0]} shapes, not for the "
                "observer's residual the estimator reads: use the estimator's "
                "own fixed threshold",
            )
        if self.estimator.dynamic_threshold and self.supervisor.threshold != "dynamic":
            raise field_error(
                "estimator",
                "dynamic_threshold",
                "takes the supervisor's dynamic thresholds: it needs "
                "supervisor.threshold = dynamic, got "
                f"{self.supervisor.threshold!r}",
            )


class ScenarioError(ConfigError):
    """A scenario that cannot be run: the message names the field."""


def validate_scenario(scenario: Scenario) -> Scenario:
    """A checked copy of ``scenario``: types, lengths, signs, choices, orders.

    The input is left as it is; vectors given as tuples or numpy arrays are
    lists of floats in the copy.

    Raises:
        ScenarioError: naming the first bad field, its value and what is allowed.
    """
    if not isinstance(scenario, Scenario):
        raise ScenarioError(f"expected a Scenario, got {scenario!r}")
    with _named("scenario "):
        return checked(scenario, joints=NUM_JOINTS)


@contextlib.contextmanager
def _named(prefix: str):
    """Raises a ConfigError inside as a ScenarioError starting with ``prefix``."""
    try:
        yield
    except ConfigError as e:
        raise ScenarioError(f"{prefix}{e}", e.field) from None


def scenario_dir() -> Path:
    """The folder of the named scenarios shipped in the package."""
    return Path(str(resources.files("lwr_safety") / "scenarios"))


def scenario_names() -> list[str]:
    """The names of the shipped scenarios, sorted."""
    return sorted(p.stem for p in scenario_dir().glob("*.yaml"))


def _data(text: str):
    """The plain data of the YAML ``text``; None for an empty document."""
    try:
        return yaml.yaml_load_data(data=text) if text.strip() else None
    except Exception as e:  # noqa: BLE001 - Drake raises RuntimeError.
        raise ScenarioError(f"not valid YAML: {e}") from None


def _load(text: str, defaults: Scenario) -> Scenario:
    """``defaults`` with the YAML ``text`` read over it (not yet validated)."""
    data = _data(text)
    try:
        return load_typed(Scenario, text, data, defaults, joints=NUM_JOINTS)
    except ConfigError as e:
        raise ScenarioError(f"scenario {e}" if e.field else str(e), e.field) from None


def _parse(text: str, source: str, defaults: Scenario) -> Scenario:
    """:func:`_load`, its errors naming ``source`` (a file, a scenario)."""
    with _named(f"{source}: "):
        return _load(text, defaults)


def is_scenario_path(name_or_path) -> bool:
    """Whether ``name_or_path`` is taken as a path rather than a shipped name.

    A ``pathlib.Path`` (any ``os.PathLike``) is a path; so is text with a
    folder separator or ending in ``.yaml`` or ``.yml``, whatever files the
    current folder holds: ``task_abort`` is the shipped scenario even beside
    a ``task_abort/`` result folder, and ``./task_abort.yaml`` is the file.
    """
    if isinstance(name_or_path, os.PathLike):
        return True
    text = str(name_or_path)
    separators = [os.sep] + ([os.altsep] if os.altsep else [])
    return any(s in text for s in separators) or text.endswith((".yaml", ".yml"))


def load_scenario(name_or_path: str | os.PathLike = "no_relaxation") -> Scenario:
    """Loads a shipped scenario by name, or a YAML file by path.

    A ``Path``, or text with a folder separator or ending in ``.yaml`` or
    ``.yml``, is a file (:func:`is_scenario_path`); other text is a shipped
    name, never shadowed by a local file (``./task_abort.yaml`` reads one).
    To vary a named scenario, copy its file (``lwr-safety list`` shows where
    they are) or use :func:`apply_overrides`.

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
    with _named(f"{source}: "):
        return validate_scenario(_load(text, Scenario()))


def as_scenario(scenario, argument: str = "scenario") -> Scenario:
    """``scenario`` (a Scenario, a shipped name or a YAML path), validated.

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
        if not all(key.split(".")):
            raise ScenarioError(f"override {item!r}: empty field name")
        with _named(f"override {item!r}: "):
            value = _data(text)
        for part in reversed(key.split(".")):
            value = {part: value}
        document = _merged(document, value)
        owners[key] = item
    try:
        return validate_scenario(_load(yaml.yaml_dump(document), scenario))
    except ScenarioError as e:
        # The override that set the field, or the section it is in.
        for key, item in reversed(owners.items()):
            if e.field and (
                f"{e.field}.".startswith(f"{key}.") or key.startswith(f"{e.field}.")
            ):
                raise ScenarioError(f"override {item!r}: {e}", e.field) from None
        raise


def _merged(old, new):
    """``new`` over ``old``: mappings merged key by key, anything else replaced."""
    if isinstance(old, dict) and isinstance(new, dict):
        return {**old, **{k: _merged(old.get(k), v) for k, v in new.items()}}
    return new


def scenario_to_yaml(scenario: Scenario) -> str:
    """Serialises a scenario to YAML text that :func:`load_scenario` reads."""
    return yaml.yaml_dump_typed(scenario)
