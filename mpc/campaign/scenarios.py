"""The scenarios of a campaign: the grid and the draws expanded, each with a deterministic id.

A :class:`Scenario` is everything one closed loop needs (a worker reads nothing else),
and its :attr:`~Scenario.id` is a hash of exactly the fields that change its result, so
that the same spec always yields the same ids (resume) and a changed setting yields new
ones. Draws are made only where something is random: a grid point without noise and
without an initial-state perturbation is one deterministic run, not ``count`` copies.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from typing import Any

from mpc.campaign.spec import CampaignSpec

__all__ = ["Scenario", "expand", "mismatch_label"]


def mismatch_label(m: float | str) -> str:
    """A mismatch as the table writes it: a preset's name, or the factor F ('0': none)."""
    return m if isinstance(m, str) else f"{float(m):g}"


@dataclass(frozen=True)
class Scenario:
    """One closed loop of a campaign.

    Attributes:
        campaign, problem, robot: names (robot None: the problem's default).
        controller: the controller's settings (its spec as a dict, ``name`` and ``kind`` included).
        mismatch: the controller model's error: a factor F (0: the plant's own model) or a preset.
        noise_std: measurement noise on q (rad); 0 for none.
        draw: draw index; seed: the draw's seed (noise and initial-state perturbation).
        x0_std: initial-state perturbation standard deviation (scalar or per component).
        x0: the nominal initial state (None: the problem's).
        duration: closed-loop time (s); simulator: the plant (None: the setup's default).
        success_tolerance: final error (state norm) under which a run counts as a success;
            it does not enter the id (it changes no trajectory).
    """

    campaign: str
    problem: str
    robot: str | None
    controller: dict[str, Any]
    mismatch: float | str
    noise_std: float
    draw: int
    seed: int
    x0_std: float | tuple[float, ...]
    x0: tuple[float, ...] | None
    duration: float
    simulator: str | None
    success_tolerance: float = field(default=0.05, compare=False)

    @property
    def key(self) -> dict[str, Any]:
        """The fields that determine the closed loop (the id's preimage)."""
        return {"problem": self.problem, "robot": self.robot, "controller": self.controller,
                "mismatch": self.mismatch, "noise_std": self.noise_std, "seed": self.seed,
                "x0_std": self.x0_std, "duration": self.duration, "simulator": self.simulator,
                **({"x0": list(self.x0)} if self.x0 is not None else {})}

    @property
    def id(self) -> str:
        """16 hex digits of the SHA-256 of :attr:`key` (stable across processes and runs)."""
        text = json.dumps(self.key, sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    @property
    def controller_key(self) -> str:
        """What a worker's cached controller depends on: system, controller settings, mismatch
        and the nominal start (a tracking controller's reference starts there)."""
        return json.dumps([self.problem, self.robot, self.controller, self.mismatch, self.x0], sort_keys=True)

    def parameters(self) -> dict[str, Any]:
        """The scenario's columns of the results table."""
        x0 = self.x0_std
        return {"scenario_id": self.id, "campaign": self.campaign, "problem": self.problem,
                "robot": self.robot or "", "controller": self.controller["name"], "kind": self.controller["kind"],
                "mismatch": mismatch_label(self.mismatch), "noise_std": float(self.noise_std), "draw": self.draw,
                "seed": self.seed, "x0_std": float(max(x0)) if isinstance(x0, tuple) else float(x0),
                "duration": float(self.duration)}


def _random(noise_std: float, x0_std: float | tuple[float, ...]) -> bool:
    spread = max(x0_std) if isinstance(x0_std, tuple) else x0_std
    return noise_std > 0 or spread > 0


def expand(spec: CampaignSpec) -> list[Scenario]:
    """Every scenario of ``spec``, robots x controllers x mismatch x noise x draws, in that order."""
    x0_std = tuple(float(v) for v in spec.draws.x0_std) if isinstance(spec.draws.x0_std, list) \
        else float(spec.draws.x0_std)
    x0 = None if spec.x0 is None else tuple(float(v) for v in spec.x0)
    out: list[Scenario] = []
    for robot in spec.robots or [None]:
        for c in spec.controllers:
            settings = c.model_dump()
            for m in spec.grid.mismatch:
                m = m if isinstance(m, str) else float(m)
                for noise in spec.grid.noise_std:
                    draws = spec.draws.count if _random(noise, x0_std) else 1
                    for d in range(draws):
                        out.append(Scenario(campaign=spec.name, problem=spec.problem, robot=robot,
                                            controller=settings, mismatch=m, noise_std=float(noise), draw=d,
                                            seed=spec.draws.seed + d, x0_std=x0_std, x0=x0, duration=float(spec.duration),
                                            simulator=spec.simulator, success_tolerance=spec.success_tolerance))
    return out
