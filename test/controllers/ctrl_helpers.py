"""Test helpers for the controller core: a sensor record with the ``Sensors`` fields and a toy delayed plant."""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, replace


@dataclass(frozen=True)
class FakeSensors:
    """Same fields/units as engine_plant_node.core.Sensors (the controllers only use these)."""

    omega_rad_s: float = 2500 * math.pi / 30
    p_man_pa: float = 60_000.0
    t_man_k: float = 300.0
    maf_kg_s: float = 0.03
    throttle_deg: float = 20.0
    lambda_sensor: float = 1.0
    time_s: float = 0.0


def with_(s: FakeSensors, **kw) -> FakeSensors:
    return replace(s, **kw)


class ToyLambdaPlant:
    """Lambda = true air / (fuel * AFR_s), seen through a pure delay of ``delay_steps`` control steps.

    ``air_scale`` is the true-air / ECU-estimate mismatch (the error the feedback must remove).
    """

    def __init__(self, air_kg_s: float, air_scale: float, delay_steps: int, afr_stoich: float = 14.68):
        self.air = air_kg_s * air_scale
        self.afr_s = afr_stoich
        self.buf = deque([1.0] * delay_steps, maxlen=delay_steps)

    def advance(self, fuel_kg_s: float) -> float:
        lam = self.air / (max(fuel_kg_s, 1e-12) * self.afr_s)
        seen = self.buf[0]
        self.buf.append(min(max(lam, 0.8), 1.3))
        return seen
