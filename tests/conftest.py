import os

# Must precede any mujoco import: the renderer picks its GL backend at import.
os.environ.setdefault("MUJOCO_GL", "egl")
