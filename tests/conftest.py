import os

# Headless MuJoCo rendering (software EGL) for every test that renders.
os.environ.setdefault("MUJOCO_GL", "egl")

# xdist workers share the cores: one intra-op thread each (torch here, OpenMP in the CLIs the tests start) instead of
# one per core in every worker, which oversubscribes the machine (a short training test: 55 s -> 15 s beside load)
if os.environ.get("PYTEST_XDIST_WORKER"):
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    import torch

    torch.set_num_threads(1)


def pytest_configure(config):
    config.addinivalue_line("markers", "waits: spends most of its wall time waiting on processes it starts (a Ray "
                                       "cluster); run first, so the other workers fill the idle core")


def pytest_collection_modifyitems(config, items):
    items.sort(key=lambda item: item.get_closest_marker("waits") is None)  # stable: the rest keep their order
