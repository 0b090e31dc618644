"""The viser 3D monitor: live sessions (live.py), replays (replay.py), the door (door.py),
the scene (scene.py) and the frame arithmetic both share (frames.py, drawing.py)."""
