"""A campaign description: the TOML file a person writes, checked before anything runs.

A campaign is a product of robots x controllers x model mismatches x noise levels x
random draws (noise seeds and initial-state perturbations) of one catalogue problem
(:mod:`mpc.presets.catalogue`), each a closed loop of ``duration`` seconds::

    name = "arm-robustness"
    problem = "rest-to-rest"           # a problem of mpc.presets.catalogue
    robots = ["planar_2dof"]           # default: the problem's own robot
    duration = 3.0                     # s, every closed loop
    # x0 = [0.0, 0.0, 0.0, 0.0]        # nominal initial state (default: the problem's)
    success_tolerance = 0.05           # a run succeeds if ||x_K - x_f|| <= this (and no step failed)

    [[controllers]]
    name = "nmpc"                      # label in the table (unique)
    kind = "nmpc"                      # nmpc | rti | ctc | low-speed | newton-euler | pd-gravity
    solver = "auto"

    [grid]
    mismatch = [0, "seed"]             # relative factors F (masses x (1 + F)) or presets; 0: none
    noise_std = [0, 0.3545]            # rad, on the measured q

    [draws]
    count = 200                        # draws per grid point where something is random
    seed = 0                           # draw d uses seed + d
    x0_std = 0.0                       # initial-state perturbation (rad, rad/s), scalar or (nx,)

    [output]
    trajectories = false               # also keep t, x, u of every run (.npz)

The schema is pydantic's (:class:`toolkit.side_data.Schema`: strict types, unknown keys
refused); the facts only the catalogue knows (problem and robot names, mismatch presets,
whether the plant has noise, simulators) are checked by :func:`check_spec`. Both raise
:class:`CampaignError` naming the file and the field.
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import Field

from mpc.presets.catalogue import CATALOGUE
from mpc.presets.controllers import MPC_KINDS
from toolkit.exceptions import ParameterError, PinmpcError
from toolkit.side_data import Finite, NonNegative, Positive, Schema, validate
from toolkit.validation import as_periods

__all__ = ["CTC_KINDS", "CampaignError", "CampaignSpec", "check_spec", "load_spec", "parse_spec"]

#: The computed-torque family, by the names of toolkit.controllers.
CTC_KINDS = ("ctc", "low-speed", "newton-euler", "pd-gravity")

#: Every controller kind.
KINDS = (*MPC_KINDS, *CTC_KINDS)

#: Metrics of a scenario the report can plot.
METRICS = ("final_error", "rms_error", "max_torque", "constraint_violation", "step_time_median_s",
           "step_time_p99_s", "wall_time_s")


class CampaignError(ParameterError):
    """A campaign description, its output directory or its table is unusable."""


class _Controller(Schema):
    name: Annotated[str, Field(min_length=1, pattern=r"^[A-Za-z0-9_.+-]+$")]


class MPCSpec(_Controller):
    """Full-NLP NMPC (:class:`mpc.nlp.nmpc.NMPC`); horizon and sampling default to the setup's (s)."""

    kind: Literal["nmpc"]
    solver: Literal["auto", "ipopt", "fatrop", "sqp"] = "auto"
    horizon: Positive | None = None
    sampling: Positive | None = None


class RTISpec(_Controller):
    """Real-time iteration (:class:`mpc.rti.RTIController`)."""

    kind: Literal["rti"]
    qp: Literal["auto", "condensed", "sparse", "riccati"] = "auto"
    horizon: Positive | None = None
    sampling: Positive | None = None


class TrackingSpec(_Controller):
    """A computed-torque law tracking a quintic from x0's q to x_f's q in ``move_time`` s
    (default 0.7 x duration), critically damped gains ω (rad/s), sampled every ``dt`` s."""

    kind: Literal["ctc", "low-speed", "newton-euler", "pd-gravity"]
    omega: Positive = 10.0
    dt: Positive = 0.01
    move_time: Positive | None = None
    torque_limit: Positive | Literal["model"] | None = None


ControllerSpec = Annotated[MPCSpec | RTISpec | TrackingSpec, Field(discriminator="kind")]


class Grid(Schema):
    mismatch: Annotated[list[Annotated[float, Field(gt=-1, allow_inf_nan=False)] | str], Field(min_length=1)] = [0.0]
    noise_std: Annotated[list[NonNegative], Field(min_length=1)] = [0.0]


class Draws(Schema):
    count: Annotated[int, Field(ge=1, le=1_000_000)] = 1
    seed: Annotated[int, Field(ge=0)] = 0
    x0_std: NonNegative | Annotated[list[NonNegative], Field(min_length=1)] = 0.0


class Output(Schema):
    trajectories: bool = False


class Report(Schema):
    metrics: Annotated[list[Literal[METRICS]], Field(min_length=1)] = ["final_error", "rms_error"]  # type: ignore[valid-type]


class CampaignSpec(Schema):
    """A validated campaign description (see the module docstring for the file)."""

    name: Annotated[str, Field(min_length=1, pattern=r"^[A-Za-z0-9_.+-]+$")]
    problem: str = "rest-to-rest"
    robots: Annotated[list[str], Field(min_length=1)] | None = None
    simulator: str | None = None
    x0: Annotated[list[Finite], Field(min_length=1)] | None = None
    duration: Positive
    success_tolerance: Positive = 0.05
    controllers: Annotated[list[ControllerSpec], Field(min_length=1)]
    grid: Grid = Grid()
    draws: Draws = Draws()
    output: Output = Output()
    report: Report = Report()


def parse_spec(data: dict[str, Any], source: str | Path = "campaign") -> CampaignSpec:
    """The :class:`CampaignSpec` of a TOML document already read, checked against the catalogue."""
    controllers = data.get("controllers") if isinstance(data, dict) else None
    for i, c in enumerate(controllers if isinstance(controllers, list) else []):
        kind = c.get("kind") if isinstance(c, dict) else None
        if kind is not None and kind not in KINDS:  # pydantic's message for a bad tag is obscure
            raise CampaignError(f"{source}: controllers[{i}].kind: unknown controller '{kind}' "
                                f"(known: {', '.join(KINDS)})")
    spec = validate(CampaignSpec, data, source, CampaignError)
    check_spec(spec, source)
    return spec


def load_spec(path: str | Path) -> CampaignSpec:
    """Read and check a campaign file; :class:`CampaignError` names the file and the field."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise CampaignError(f"{path}: no such campaign file") from None
    except UnicodeDecodeError as exc:  # TOML is UTF-8
        raise CampaignError(f"{path}: not UTF-8 text (byte 0x{exc.object[exc.start]:02x} at offset {exc.start}): "
                            "save the campaign file as UTF-8") from None
    except OSError as exc:
        raise CampaignError(f"{path}: cannot read the campaign file ({exc.strerror})") from None
    except tomllib.TOMLDecodeError as exc:
        raise CampaignError(f"{path}: not valid TOML ({exc})") from None
    return parse_spec(data, path.name)


def check_spec(spec: CampaignSpec, source: str | Path = "campaign") -> None:
    """What only the catalogue knows: problem, robots, mismatch presets, noise, simulator."""
    def fail(field: str, message: str) -> None:
        raise CampaignError(f"{source}: {field}: {message}")

    names = [c.name for c in spec.controllers]
    for i, name in enumerate(names):
        if name in names[:i]:
            fail(f"controllers[{i}].name", f"'{name}' is used twice (labels must be unique)")
    if spec.problem not in CATALOGUE:
        fail("problem", f"unknown problem '{spec.problem}' (known: {', '.join(CATALOGUE)})")
    entry = CATALOGUE[spec.problem]
    robots = spec.robots or [entry.default_robot]
    for i, robot in enumerate(robots):
        try:
            _, setup = entry.setup(robot)
        except ParameterError as exc:
            fail(f"robots[{i}]", str(exc))
        system = None
        if spec.robots is not None:
            try:  # a robot the loader does not know, or the problem cannot pose, would fail every scenario
                setup.load(robot)
            except PinmpcError as exc:
                fail(f"robots[{i}]", str(exc))
            try:
                system = setup.default_system(robot)
            except PinmpcError as exc:
                fail(f"robots[{i}]", f"the {spec.problem} problem cannot be posed on '{robot}': {exc}")
        for j, m in enumerate(spec.grid.mismatch):
            if isinstance(m, str) and m not in setup.mismatch_presets:
                known = ", ".join(setup.mismatch_presets) or "none"
                fail(f"grid.mismatch[{j}]", f"unknown preset '{m}' for {robot} (presets: {known}; or a factor F)")
        if not setup.noise and any(s > 0 for s in spec.grid.noise_std):
            fail("grid.noise_std", f"the {spec.problem} plant of {robot} has no measurement noise: use [0]")
        if spec.simulator is not None and spec.simulator not in setup.simulators:
            fail("simulator", f"'{spec.simulator}' is not a plant of {robot} (choose {', '.join(setup.simulators)})")
        sized = {"x0": spec.x0, "draws.x0_std": spec.draws.x0_std if isinstance(spec.draws.x0_std, list) else None}
        if any(v is not None for v in sized.values()):
            nx = (system or setup.default_system(robot))[1].nx  # the state size needs the model: built only then
            for field, value in sized.items():
                if value is not None and len(value) != nx:
                    fail(field, f"has {len(value)} entries; the {spec.problem} state of {robot} has {nx}")
        for k, c in enumerate(spec.controllers):
            period = getattr(c, "dt", None) or getattr(c, "sampling", None) or setup.sampling
            try:
                as_periods(spec.duration, period, "duration", error=CampaignError)
            except CampaignError as exc:
                fail("duration", f"{exc} of controllers[{k}] ('{c.name}')")
