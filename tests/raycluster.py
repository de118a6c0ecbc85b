"""What the Ray tests need: Ray itself and a loopback-only network namespace (`unshare`). Missing, a test
skips; with BOXTWIN_REQUIRE_RAY=1 (set by .ci/run) it fails."""
import os
import shutil
import secrets
import subprocess
from pathlib import Path

import pytest

REQUIRED = os.environ.get("BOXTWIN_REQUIRE_RAY") == "1"
ROOT = Path(__file__).resolve().parents[1]
NAMESPACE = ["unshare", "--net", "--pid", "--fork", "--mount-proc"]


def need(ok: bool, why: str):
    if not ok:
        if REQUIRED:
            pytest.fail(f"{why} (BOXTWIN_REQUIRE_RAY=1)")
        pytest.skip(why)


def require_ray():
    try:
        import ray
    except ImportError:
        ray = None
    need(ray is not None, "Ray is not installed: pip install -e .[ray]")
    return ray


def require_namespace():
    ok = shutil.which("unshare") is not None and shutil.which("ip") is not None
    ok = ok and subprocess.run([*NAMESPACE, "true"], capture_output=True).returncode == 0
    need(ok, "cannot make a network namespace (`unshare --net --pid --fork --mount-proc`)")


def start_in_namespace(script: str) -> subprocess.Popen:
    """Start a bash script in a fresh network + PID namespace with only loopback up, from the repository root
    (text pipes for stdout and stderr); every process it starts ends with it."""
    # Ray >= 2.61 starts clusters with token authentication: every node and driver in the namespace shares one token
    token = secrets.token_hex(16)
    return subprocess.Popen([*NAMESPACE, "bash", "-c", f"ip link set lo up\nexport RAY_USAGE_STATS_ENABLED=0\nexport RAY_AUTH_TOKEN={token}\n" + script],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def finish(proc: subprocess.Popen, timeout: float = 420) -> subprocess.CompletedProcess:
    """Wait for a start_in_namespace script; its exit status and output."""
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        raise
    return subprocess.CompletedProcess(proc.args, proc.returncode, out, err)
