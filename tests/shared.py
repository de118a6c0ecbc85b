"""Test helpers shared across modules."""
import os
from pathlib import Path


def shared_dir(tmp_path_factory, name: str, build) -> Path:
    """A directory that ``build(path)`` fills once per test session, shared by every xdist worker (the others wait
    for it and reuse the files), for module fixtures that run a whole job: each worker running one of the
    module's tests would otherwise run the job again."""
    from filelock import FileLock

    root = tmp_path_factory.getbasetemp()
    if os.environ.get("PYTEST_XDIST_WORKER"):
        root = root.parent  # the session's directory, above the workers' own
    d = root / f"shared-{name}"
    with FileLock(str(d) + ".lock"):
        if not (d / ".done").exists():
            d.mkdir(exist_ok=True)
            build(d)
            (d / ".done").touch()
    return d
