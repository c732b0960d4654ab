"""Pixels and figures: `gl` (off-screen GL backend), `frames` (drawing a frame), `video`
(writing frames), `plots` (matplotlib figures), `report` (the training report)."""
