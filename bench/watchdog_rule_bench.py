"""Which open-loop fuel should the plant's watchdog apply while no controller answers? In process (not a test):
the tuned PID drives NEDC's first 195 s; in each 2-s window starting every 5 s the watchdog's rule fuels instead
(the PID keeps running unseen, as a standby would), and the steps with in-cylinder lambda outside [0.8, 1.3] (not
in fuel cut) are counted per rule, side by side:
- ``none``: the PID itself over the same window (the reference);
- ``throttle``: the air through the throttle / AFR_stoich (the plant's rule, afr_hil_common.lockstep);
- ``port``: the air the cylinders draw (speed-density with the model's own volumetric efficiency) / AFR_stoich.

Run: .venv/bin/python bench/watchdog_rule_bench.py   (about 3 min)
"""
import numpy as np
from afr_controller_node.core import make_controller
from drive_cycle_node.core.scenarios import make_scenario
from engine_plant_node.core import EngineSim, load_engine_params
from engine_plant_node.core import layout as L
from afr_bench.lab.harness import run_closed_loop

params = load_engine_params()
afr_s = params.fuel.afr_stoich
W = 200
starts = list(range(500, 19500, 500))

class WD:
    def __init__(self, sim, rule, k0):
        self.sim, self.rule, self.k0, self.k = sim, rule, k0, 0
        self.pid = make_controller("pid")
        self.name = "wd"
    def reset(self): pass
    def step(self, s, dt):
        k = self.k; self.k += 1
        f = self.pid.step(s, dt)
        if self.rule is not None and self.k0 <= k < self.k0 + W:
            return float(self.sim.outputs[self.rule]) / afr_s
        return f
    def track(self, *a): pass

res = {}
for name, rule in (("none", None), ("throttle", L.O_MDOT_TH), ("port", L.O_MDOT_PORT)):
    outs = []
    for k0 in starts:
        sim = EngineSim(params, speed_rpm=850.0, throttle_deg=8.58)
        c = WD(sim, rule, k0)
        r = run_closed_loop(params, make_scenario("nedc"), c, sim=sim, duration_s=(k0 + W + 100) * 0.01)
        o = r.outputs
        lam = o[k0 + 1:k0 + W + 1, L.O_LAMCYL]
        cut = (o[k0 + 1:k0 + W + 1, L.O_FLAGS].astype(int) & (L.FLAG_FUEL_CUT)) != 0
        out = int(((lam < 0.8) | (lam > 1.3))[~cut].sum())
        outs.append((k0, out, round(float(np.min(lam[~cut])) if (~cut).any() else 1, 3), round(float(np.max(lam[~cut])) if (~cut).any() else 1, 3)))
    res[name] = outs
    print(name, "total out", sum(x[1] for x in outs), "windows with out", sum(1 for x in outs if x[1]), flush=True)
for i, k0 in enumerate(starts):
    print(k0, [res[n][i][1:] for n in res])
