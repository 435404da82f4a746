"""The fixed furniture of every scene: the table, and the wall some relations need behind the anchor."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass
class Wall:
    """A vertical wall whose front face is the plane ``x = x`` [m], facing +x."""

    x: float = -0.3
    thickness: float = 0.04
    width: float = 1.6
    height: float = 1.0
    rgba: tuple = (0.82, 0.80, 0.76, 1.0)


@dataclass
class Table:
    """A table whose top is the plane z = 0, centred at ``(x, y)``."""

    size_x: float = 1.2
    size_y: float = 1.6
    thickness: float = 0.05
    x: float = 0.0
    y: float = 0.0
