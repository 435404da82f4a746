"""Offline stand-ins for the learned models: the simulated goal and grasp editors, depth and hand estimator.

They run the benchmark on machines without the real models. Together with
``imengine_core/evaluation`` this package is the only code that may read the sealed
records (``sealed/record.py``, ``sealed/grasp_record.py``) and the edit sidecar
(``sealed/sidecar.py``); ``imengine_core/backends.py`` builds them.
"""
