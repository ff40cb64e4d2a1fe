"""Result tables: our metrics (afr_bench.metrics.RunMetrics, computed from the bags by afr_bench.report) next to
the thesis's numbers, as markdown and CSV. No metric is computed here: only selection, formatting and the
thesis's "comparison" percentages (afr_bench.metrics.improvement_pct).
"""
from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass
from typing import Iterable, Mapping, Sequence

from afr_bench import metrics as M

# Thesis values (tables 5.3, 5.4, 5.5, 6.7, 6.8, 6.9), keyed by our controller names. The PID columns of the
# chapter-6 tables are the thesis's optimised PID (P=35.75, I=156.5), which our tuned PID stands beside.
THESIS = {
    # table 5.3: settling time of 1 % [s] and maximum output error, normalised (lambda/lambda_d - 1): the thesis's
    # output error settles "within 0.01", which it calls 1 % (5.3.3 text, lines 2012/2186/2202 of the thesis file).
    # Its row "PID control" (-0.396) is P=16.75, I=107.5 (first optimisation); "Optimized PID" (-0.339) is
    # P=35.75, I=156.5 = the gains our "pid_thesis" maps, and the PID our tuned PID stands beside.
    # NN: settling "0.1 s longer than the Fuzzy" (6.4), maximum error 0.138 (7.1 conclusions).
    "step": {
        "no_feedback": {"settling_time_s": 3.3, "max_error_norm": -0.413},
        "pid_thesis": {"settling_time_s": 1.8, "max_error_norm": -0.339},
        "pid_tuned": {"settling_time_s": 1.8, "max_error_norm": -0.339},
        "fuzzy_pid": {"settling_time_s": 1.4, "max_error_norm": -0.213},
        "nn": {"settling_time_s": 1.5, "max_error_norm": -0.138},
    },
    "fig5_13/torque_100nm": {   # table 5.4
        "pid_tuned": {"lambda_error_integral_s": 0.3550, "up_peak_afr": 15.5007, "down_peak_afr": 14.2295},
        "fuzzy_pid": {"lambda_error_integral_s": 0.2474, "up_peak_afr": 15.2717, "down_peak_afr": 14.3804},
    },
    "fig5_13/speed_2500rpm": {   # table 5.5
        "pid_tuned": {"lambda_error_integral_s": 0.3501, "up_peak_afr": 16.1452, "down_peak_afr": 14.5588},
        "fuzzy_pid": {"lambda_error_integral_s": 0.3013, "up_peak_afr": 15.9033, "down_peak_afr": 14.5913},
    },
    "cycles/nedc": {   # table 6.7
        "pid_tuned": {"nox_pct": 91.604, "hc_pct": 91.849, "co_pct": 90.244, "lambda_error_integral_s": 2.301,
                      "afr_std": 0.035214},
        "fuzzy_pid": {"nox_pct": 94.276, "hc_pct": 93.187, "co_pct": 92.414, "lambda_error_integral_s": 1.26,
                      "afr_std": 0.020234},
        "nn": {"nox_pct": 97.157, "hc_pct": 94.857, "co_pct": 94.402, "lambda_error_integral_s": 0.2899,
               "afr_std": 0.006769},
    },
    "cycles/ftp75": {   # table 6.8
        "pid_tuned": {"nox_pct": 87.626, "hc_pct": 89.586, "co_pct": 86.773, "lambda_error_integral_s": 5.614,
                      "afr_std": 0.059117},
        "fuzzy_pid": {"nox_pct": 90.846, "hc_pct": 91.499, "co_pct": 90.226, "lambda_error_integral_s": 3.223,
                      "afr_std": 0.033915},
        "nn": {"nox_pct": 95.711, "hc_pct": 94.326, "co_pct": 94.019, "lambda_error_integral_s": 0.8787,
               "afr_std": 0.010519},
    },
    "cycles/japan_10_15mode": {   # table 6.9
        "pid_tuned": {"nox_pct": 88.275, "hc_pct": 90.819, "co_pct": 89.133, "lambda_error_integral_s": 1.551,
                      "afr_std": 0.038518},
        "fuzzy_pid": {"nox_pct": 92.550, "hc_pct": 92.670, "co_pct": 92.069, "lambda_error_integral_s": 0.8438,
                      "afr_std": 0.021777},
        "nn": {"nox_pct": 96.930, "hc_pct": 94.824, "co_pct": 94.416, "lambda_error_integral_s": 0.1977,
               "afr_std": 0.006482},
    },
}

# Columns per table layout: (key, header, format)
COLUMNS = {
    "step": [("settling_time_s", "settling ±1 % [s]", ".3f"), ("max_error_norm", "max output error [λ/λ_d−1]", "+.4f"),
             ("max_error_afr", "max error [AFR]", "+.4f"), ("max_error_time_s", "at [s]", ".2f"), ("lambda_error_integral_s", "error integration [λ·s]", ".4f")],
    "transient": [("lambda_error_integral_s", "error integration [λ·s]", ".4f"),
                  ("up_peak_afr", "up max [AFR]", ".4f"), ("down_peak_afr", "down max [AFR]", ".4f"),
                  ("max_error_afr", "max error [AFR]", "+.4f"), ("afr_std", "AFR std [-]", ".4f")],
    "pulse": [("pulse_settled_mu_pct", "max |μ| 1-5 s after an edge [%]", ".3f"),
              ("pulse_peak_mu_pct", "peak |μ| [%]", ".3f"), ("lambda_error_integral_s", "error integration [λ·s]", ".4f"),
              ("afr_std", "AFR std [-]", ".4f")],
    "cycle": [("nox_pct", "NOx [%]", ".3f"), ("hc_pct", "HC [%]", ".3f"), ("co_pct", "CO [%]", ".3f"),
              ("lambda_error_integral_s", "output error integration [λ·s]", ".4f"),
              ("afr_std", "AFR std [-]", ".6f"), ("max_error_afr", "max error [AFR]", "+.3f")],
}


def metric_value(m: M.RunMetrics, key: str) -> float | None:
    """One number of a RunMetrics by column key (efficiencies flattened)."""
    if key in ("nox_pct", "hc_pct", "co_pct"):
        return None if m.efficiencies is None else float(getattr(m.efficiencies, key))
    v = getattr(m, key)
    return None if v is None else float(v)


def _fmt(v: float | None, spec: str) -> str:
    if v is None:
        return "–"
    if math.isinf(v):
        return "not settled"
    if math.isnan(v):
        return "nan"
    return format(v, spec)


@dataclass(frozen=True)
class Row:
    controller: str          # our controller name
    label: str               # header label
    metrics: M.RunMetrics | None
    status: str = "ok"       # "ok" or why there are no metrics (run failed)
    excluded_samples: int = 0


def _excluded(m: M.RunMetrics | None) -> int:
    if m is None:
        return 0
    for n in m.notes:
        if n.endswith("sample(s) excluded"):
            return int(n.split()[0])
    return 0


def make_rows(metrics: Mapping[str, M.RunMetrics | None], labels: Mapping[str, str],
              status: Mapping[str, str] | None = None) -> list[Row]:
    return [Row(c, labels.get(c, c), m, (status or {}).get(c, "ok" if m is not None else "no data"),
                _excluded(m)) for c, m in metrics.items()]


def markdown(rows: Sequence[Row], layout: str, thesis_key: str | None = None) -> str:
    """Markdown table: one row per controller, our columns, then the thesis's value of the same column."""
    cols = COLUMNS[layout]
    thesis = THESIS.get(thesis_key or "", {})
    tcols = [c for c in cols if any(c[0] in v for v in thesis.values())]
    head = ["controller"] + [h for _, h, _ in cols] + [f"thesis {h}" for _, h, _ in tcols] + ["excluded steps"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        if r.metrics is None:
            cells = [f"run failed: {r.status}"] + [""] * (len(cols) - 1)
        else:
            cells = [_fmt(metric_value(r.metrics, k), f) for k, _, f in cols]
        th = thesis.get(r.controller, {})
        tcells = [_fmt(th.get(k), f) if k in th else "" for k, _, f in tcols]
        lines.append("| " + " | ".join([r.label] + cells + tcells + [str(r.excluded_samples)]) + " |")
    return "\n".join(lines) + "\n"


def comparison(rows: Sequence[Row], reference: str, candidate: str, target_afr: float,
               keys: Iterable[str] = ("lambda_error_integral_s", "up_peak_afr", "down_peak_afr",
                                      "max_error_afr")) -> dict[str, float | None]:
    """The thesis's "Comparison" row: reduction [%] of candidate vs reference (error integration against 0,
    peaks against the target AFR, max error against 0)."""
    by = {r.controller: r.metrics for r in rows}
    ref, cand = by.get(reference), by.get(candidate)
    out: dict[str, float | None] = {}
    for k in keys:
        if ref is None or cand is None:
            out[k] = None
            continue
        a, b = metric_value(ref, k), metric_value(cand, k)
        tgt = target_afr if k in ("up_peak_afr", "down_peak_afr") else 0.0
        try:
            out[k] = None if a is None or b is None else M.improvement_pct(a, b, tgt)
        except ValueError:
            out[k] = None
    return out


def comparison_markdown(rows: Sequence[Row], pairs: Sequence[tuple[str, str]], target_afr: float,
                        labels: Mapping[str, str]) -> str:
    keys = ("lambda_error_integral_s", "up_peak_afr", "down_peak_afr", "max_error_afr")
    head = ["reduction of", "error integration", "up max − target", "target − down max", "|max error|"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for ref, cand in pairs:
        c = comparison(rows, ref, cand, target_afr, keys)
        lines.append("| " + " | ".join([f"{labels.get(cand, cand)} vs {labels.get(ref, ref)}"] +
                                       [_fmt(c[k], "+.1f") + (" %" if c[k] is not None else "") for k in keys])
                     + " |")
    return "\n".join(lines) + "\n"


CSV_FIELDS = ["experiment", "test", "controller", "status", "duration_s", "target_afr", "settling_time_s",
              "max_error_afr", "max_error_time_s", "lambda_error_integral_s", "afr_error_integral_s", "up_peak_afr",
              "down_peak_afr", "afr_std", "afr_mean", "nox_pct", "hc_pct", "co_pct", "excluded_samples"]


def csv_text(records: Iterable[tuple[str, str, Row]]) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=CSV_FIELDS, lineterminator="\n")
    w.writeheader()
    for exp, test, r in records:
        d = {"experiment": exp, "test": test, "controller": r.controller, "status": r.status,
             "excluded_samples": r.excluded_samples}
        if r.metrics is not None:
            for k in CSV_FIELDS[4:-1]:
                v = metric_value(r.metrics, k)
                d[k] = "" if v is None else (repr(v) if not math.isinf(v) else "inf")
        w.writerow(d)
    return buf.getvalue()
