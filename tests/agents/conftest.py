import pytest

from agents import grid_kernel


@pytest.fixture(params=["cpp", "torch"])
def both_grid_paths(request, monkeypatch):
    """Run a test on both grid paths: the compiled CPU kernel and pure torch (use with pytest.mark.usefixtures)."""
    monkeypatch.setenv("BOXTWIN_GRID_KERNEL", "auto")
    if request.param == "cpp" and grid_kernel.get() is None:
        pytest.skip("the grid kernel could not be built here (no C++ compiler?)")
    monkeypatch.setenv("BOXTWIN_GRID_KERNEL", request.param)
    return request.param
