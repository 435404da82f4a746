"""Offline stand-ins for the learned models: the simulated goal and grasp editors, depth and hand estimator.

They run the benchmark on machines without the real models. Together with
``imengine_core/evaluation`` this package is the only code that may read the sealed
records (``evaluation/record.py``, ``evaluation/grasp_record.py``) and the edit sidecar
(``simulated/sidecar.py``); ``imengine_core/backends.py`` builds them.
"""
