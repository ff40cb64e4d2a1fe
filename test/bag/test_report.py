"""afr_bench.report on small synthetic bags.

Success means: the report command writes the PNG figures (valid PNG files) and a markdown table whose numbers
are the metrics of the recorded signals -- e.g. the settling time of a first-order AFR recovery after a
throttle step equals its closed form tau*ln(A/(0.01*target)), detected automatically from the throttle step --
and two bags are compared side by side.
"""
import json
import math

import pytest

from afr_bench import report as RP
from afr_bench.bag.writer import BagWriter
from bagtest_util import T0_NS, DT_NS, catalyst, engine_state, injector

TAU, AMP, T_STEP = 0.3, 1.47, 1.0  # 10 % lean spike at the throttle step, decaying with tau


def make_run(path, amp, with_catalyst, steps=400, flag_steps=()):
    with BagWriter(path) as w:
        w.add_topic("/engine/state", "afr_hil_msgs/msg/EngineState")
        w.add_topic("/plant/injector_cmd", "afr_hil_msgs/msg/InjectorCommand")
        if with_catalyst:
            w.add_topic("/catalyst/state", "afr_hil_msgs/msg/CatalystState")
        for k in range(steps):
            t = k * 0.01
            afr = 14.7 + (amp * math.exp(-(t - T_STEP) / TAU) if t >= T_STEP - 1e-9 else 0.0)
            thr = 10.0 if t < T_STEP - 1e-9 else 20.0
            flags = (2 | 256) if k in flag_steps else 0   # overrun cut: zero fuel command, the charge does not burn
            w.write("/engine/state", engine_state(k, afr=afr, throttle_deg=thr, flags=flags), T0_NS + k * DT_NS)
            w.write("/plant/injector_cmd", injector(k, 1.0 + 0.001 * k), T0_NS + k * DT_NS + 1)
            if with_catalyst:
                w.write("/catalyst/state", catalyst(k, afr, 90.0, 92.0, 94.0), T0_NS + k * DT_NS + 2)


def test_report_figures_and_table(tmp_path):
    a, b = tmp_path / "pid", tmp_path / "nn"
    make_run(a, AMP, with_catalyst=True)
    make_run(b, AMP / 2, with_catalyst=False, flag_steps=range(300, 310))
    out = tmp_path / "rep"
    assert RP.main([str(a), str(b), "--out", str(out), "--names", "PID", "NN"]) == 0
    for name in ("afr.png", "lambda.png", "engine.png", "catalyst.png"):
        data = (out / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000, name
    md = (out / "report.md").read_text()
    assert "| metric | PID | NN |" in md and "![afr](afr.png)" in md
    assert "disturbance at 1.00 s (largest throttle step)" in md
    m = json.loads((out / "metrics.json").read_text())
    # Closed form: |e|/target = (A/14.7) exp(-(t-1)/tau) = 0.01 -> t - 1 = tau ln(A / 0.147).
    assert m[0]["settling_time_s"] == pytest.approx(TAU * math.log(AMP / 0.147), abs=1e-3)
    assert m[1]["settling_time_s"] == pytest.approx(TAU * math.log(AMP / 2 / 0.147), abs=1e-3)
    assert m[0]["max_error_afr"] == pytest.approx(AMP) and m[0]["up_peak_afr"] == pytest.approx(14.7 + AMP)
    # Recorded efficiencies are used as recorded; the second run's are computed from the AFR (appendix D).
    assert m[0]["efficiencies"]["nox_pct"] == pytest.approx(90.0)
    assert "computed from the AFR" in md and 0.0 <= m[1]["efficiencies"]["nox_pct"] <= 100.0
    assert "10 sample(s) excluded" in " ".join(m[1]["notes"])  # fuel-cut steps left out


def test_report_single_bag_default_out_and_errors(tmp_path, capsys):
    a = tmp_path / "one"
    make_run(a, AMP, with_catalyst=True, steps=200)
    assert RP.main([str(a), "--disturbance-s", "none", "--no-figures"]) == 0
    assert (a / "report" / "report.md").exists() and not (a / "report" / "afr.png").exists()
    assert "settling" not in (a / "report" / "report.md").read_text()
    empty = tmp_path / "empty"
    with BagWriter(empty) as w:
        w.add_topic("/plant/injector_cmd", "afr_hil_msgs/msg/InjectorCommand")
    assert RP.main([str(empty)]) == 2
    assert "no /engine/state" in capsys.readouterr().err
    assert RP.main([str(a), "--disturbance-s", "soon"]) == 2


def test_one_pass_loader_dedupes_steps_and_the_cache_gives_the_same_run(tmp_path):
    """Success: a step published twice counts once (first message kept), every topic lands in its group, and
    experiments.rundata (no CRC check + npz cache) returns exactly report.load_run's arrays, from the cache too."""
    import numpy as np
    from afr_bench.experiments import rundata

    bag = tmp_path / "dup"
    with BagWriter(bag) as w:
        w.add_topic("/engine/state", "afr_hil_msgs/msg/EngineState")
        w.add_topic("/plant/injector_cmd", "afr_hil_msgs/msg/InjectorCommand")
        for k in range(50):
            w.write("/engine/state", engine_state(k, afr=14.0 + 0.01 * k), T0_NS + k * DT_NS)
            if k == 20:  # a re-published step with another value must not replace the first
                w.write("/engine/state", engine_state(k, afr=99.0), T0_NS + k * DT_NS + 5)
            w.write("/plant/injector_cmd", injector(k, 2.0 + k), T0_NS + k * DT_NS + 1)
    run = RP.load_run(bag)
    assert run.state["step"].tolist() == list(range(50))
    assert run.state["afr_cylinder"][20] == pytest.approx(14.2)
    assert run.injector["fuel_mass_flow_g_s"][49] == pytest.approx(51.0) and run.catalyst["step"].size == 0
    fresh = rundata.load_run(bag)
    assert (bag / rundata.CACHE).is_file()
    cached = rundata.load_run(bag)
    for other in (fresh, cached):
        assert other.controller == run.controller
        for g in ("state", "injector", "catalyst", "vehicle"):
            a, b = getattr(run, g), getattr(other, g)
            assert a.keys() == b.keys() and all(np.array_equal(a[k], b[k]) for k in a), g


def test_a_zero_fuel_command_on_a_burning_charge_counts_but_an_overrun_cut_does_not(tmp_path):
    """FLAG_FUEL_CUT only says the fuel command was 0. At a tip-out the ecu's film inverse closes the injector
    while the wall film still feeds a burnable charge: that is combustion and must count (else the worst part of
    its transient would be hidden); a cut whose charge misfires (FLAG_MISFIRE) or is leaner than the flammability
    limit is not a combustion AFR. Success: only the second kind is excluded."""
    from types import SimpleNamespace

    import numpy as np

    n = 50
    flags = np.zeros(n, dtype=np.int64)
    flags[10:15] = 2            # zero command, charge burns (lambda 0.9)
    flags[30:35] = 2 | 256      # overrun cut, misfire
    flags[40:42] = 2            # zero command, charge beyond the lean limit (film dry)
    lam = np.full(n, 1.0)
    lam[10:15], lam[40:42] = 0.9, 5.0
    st = {"time_s": np.arange(n) * 0.01, "flags": flags, "lambda_cylinder": lam, "afr_cylinder": lam * 14.7,
          "step": np.arange(n), "throttle_deg": np.full(n, 10.0)}
    run = SimpleNamespace(name="r", state=st, catalyst=None, catalyst_source=None, stoich_afr=14.7)
    try:
        m = RP.run_metrics(run, 14.7, "cylinder", None, None, None, False)
    except AttributeError as exc:   # the fake run lacks a field run_metrics reads: name it
        pytest.fail(f"fake run incomplete: {exc}")
    assert "7 sample(s) excluded" in " ".join(m.notes)
    assert m.down_peak_afr == pytest.approx(0.9 * 14.7)
