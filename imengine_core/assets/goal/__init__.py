"""Goal-generation assets: targets, anchors and their relation samplers."""
