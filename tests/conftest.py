import os

# Headless MuJoCo rendering (software EGL) for every test that renders.
os.environ.setdefault("MUJOCO_GL", "egl")

# xdist workers share the cores: one intra-op thread each (torch here, OpenMP in the CLIs the tests start) instead of
# one per core in every worker, which oversubscribes the machine (a short training test: 55 s -> 15 s beside load)
if os.environ.get("PYTEST_XDIST_WORKER"):
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    import torch

    torch.set_num_threads(1)

