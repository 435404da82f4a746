"""Relation predicates of the goal tasks (registered by name)."""

from __future__ import annotations
