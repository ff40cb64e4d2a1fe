"""The thesis's controller comparison on the distributed bench (issue 7).

Modules (domain ids come from ``afr_bench.domains``): ``specs`` (controllers,
experiments, runs), ``bench`` (one run = plant, input node, controller(s), catalyst, recorder as OS processes in
lockstep), ``tables`` (metrics -> markdown/CSV tables next to the thesis's numbers), ``runner``
(``afr-bench experiments``), ``demo`` (the README's main demo).
"""
