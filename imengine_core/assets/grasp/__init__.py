"""Grasp-synthesis objects with functional-region annotations."""
