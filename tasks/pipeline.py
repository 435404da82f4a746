"""The default pipeline: the stages whose core APIs are in place, in order."""

from __future__ import annotations

from .common import Stage, register_pipeline
from .render import render

# Edit, perceive, validate and trajectory stages join here as their core APIs settle.
STAGES = [Stage("render", render)]

register_pipeline("default", goal=STAGES, grasp=STAGES)
