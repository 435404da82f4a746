"""Sealed ground truth: what the simulated editors depicted, and the edit's true-depth sidecar.

Written by ``imengine_core.simulated``; read only there and by ``imengine_core.evaluation``.
"""
