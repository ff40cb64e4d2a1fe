# Three-way catalytic converter conversion efficiency lookup tables (thesis appendix D, after
# Stefanopoulou 1996). Efficiencies are looked up at the exhaust AFR with linear interpolation between
# breakpoints and clamped (held at the end values) outside the first/last breakpoint.
nox:
  breakpoints_afr:
    value: [5, 14.1, 14.2, 14.3, 14.4, 14.5, 14.6, 14.62, 14.64, 14.66, 14.664, 14.674, 14.682, 14.692,
            14.701, 14.709, 14.719, 14.726, 14.731, 14.75, 14.774, 14.79, 14.8, 30]
    unit: "-"
    source: "thesis appendix D, table 1 (NOx) breakpoints"
  efficiency_pct:
    value: [91, 91, 91, 91, 92, 93, 96, 96.8, 97.4, 98, 98, 90, 80, 70, 60, 50, 40, 35, 30, 20, 10, 3, 0, 0]
    unit: "%"
    source: "thesis appendix D, table 1 (NOx) table data"
hc:
  breakpoints_afr:
    value: [5, 14.1, 14.3, 14.37, 14.4, 14.46, 14.5, 14.542, 14.6, 14.62, 14.64, 14.65, 14.668, 14.7, 14.72,
            14.74, 14.76, 14.78, 14.8, 14.83, 30]
    unit: "-"
    source: "thesis appendix D, table 2 (HC) breakpoints"
  efficiency_pct:
    value: [20, 26, 42, 50, 53, 60, 64.4, 70, 78, 81.6, 86, 90, 96.8, 95.5, 94.8, 94.1, 93.85, 93.3, 93.2, 93, 93]
    unit: "%"
    source: "thesis appendix D, table 2 (HC) table data"
co:
  breakpoints_afr:
    value: [5, 14.3, 14.4, 14.42, 14.466, 14.5, 14.519, 14.552, 14.583, 14.6, 14.61, 14.62, 14.64, 14.65, 14.66,
            14.67, 14.68, 14.7, 14.72, 14.74, 14.76, 14.78, 30]
    unit: "-"
    source: "thesis appendix D, table 3 (CO) breakpoints"
  efficiency_pct:
    value: [4, 9.5, 17, 20, 30, 35, 40, 50, 60, 65.6, 70, 74.1, 84, 90, 93, 97.5, 98.5, 99.1, 99.24, 99.37, 99.49,
            99.6, 99.7]
    unit: "%"
    source: "thesis appendix D, table 3 (CO) table data"
