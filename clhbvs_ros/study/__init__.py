"""Monte-Carlo studies of the offline closed loop on Dask (``python -m clhbvs_ros.sweep``).

From the study file to the outputs: ``spec`` (the study file and its one-line errors),
``sampling`` (the seeded draws of the samples), ``worker`` (one run on a Dask worker),
``runner`` (the cluster, the progress bar, --resume), ``results`` (results.csv and
summary.md), ``plots``. The gain tuning (:mod:`clhbvs_ros.tuning`) runs on the same runner.
"""
