"""Robust gain tuning of CL-HBVS with Optuna on Dask (``python -m clhbvs_ros.tune``).

``objective`` (the search space, the perturbed plants, one run and the score of a trial),
``search`` (the Optuna ask-and-tell loop on :mod:`clhbvs_ros.study.runner`'s Dask client,
--resume), ``report`` (gains.yaml, report.md, convergence.png).
"""
