"""Ray as agents.train's collection backend: an explicit cluster, resources checked before any work, and
weight pushes that are verified on every actor.

    python -m agents.train ppo --env env1 --backend ray --num-collectors 2                        # private local Ray
    python -m agents.train ppo --env env1 --backend ray --ray-address HEAD:6379 --num-collectors 8 --collector-cpus 1

TorchRL's ``RayCollector`` runs the collector actors. Its default weight sync (Gloo) refuses non-contiguous
(``channels_last``) parameters and reports a slow or failed actor only as a 60 s rendezvous timeout; its object-store
updater is fire-and-forget. ``WeightPush`` sends contiguous copies through Ray's object store with the collectors'
public ``update_policy_weights_``, waits for every actor (an actor's exception is raised here with its own
message) and reads each actor's policy weights back to compare them with the learner's, bit for bit.
"""
from __future__ import annotations

import os
import socket

import torch

LOCAL = "local"  # --ray-address: a private Ray instance on this machine, never a running cluster


class RayBackendError(RuntimeError):
    """The cluster cannot run the requested collectors, an actor failed, or its weights differ from the learner's."""


def connect(address: str, num_collectors: int, collector_cpus: float) -> dict:
    """Start or join Ray and check its CPUs against ``num_collectors * collector_cpus``.

    address: ``"local"`` (a private instance with this machine's CPUs; ``RAY_ADDRESS`` and running clusters are
    ignored) or ``host:port`` of a running cluster's head (GCS port). Returns ``{"address", "cpus", "nodes"}``.
    """
    import ray

    need = num_collectors * collector_cpus
    if address != LOCAL:
        _reachable(address)
    if ray.is_initialized():
        ray.shutdown()
    kw = dict(include_dashboard=False, log_to_driver=False, configure_logging=False)  # actor errors arrive as exceptions
    try:
        if address == LOCAL:
            ray.init(address="local", num_cpus=os.cpu_count() or 1, **kw)
        else:
            ray.init(address=address, **kw)
    except (ConnectionError, RuntimeError, ValueError) as err:
        raise RayBackendError(f"--ray-address {address}: cannot connect ({str(err).splitlines()[0]}); "
                              f"start the cluster (`ray start --head --port PORT`) or pass --ray-address local") from None
    cpus = float(ray.cluster_resources().get("CPU", 0.0))
    nodes = sum(1 for n in ray.nodes() if n.get("Alive"))
    if cpus + 1e-9 < need:
        ray.shutdown()
        raise RayBackendError(f"--num-collectors {num_collectors} x --collector-cpus {collector_cpus:g} needs {need:g} CPUs; "
                              f"the cluster at {address} has {cpus:g} on {nodes} node(s): lower them or add nodes")
    return {"address": address, "cpus": cpus, "nodes": nodes}


def _reachable(address: str, timeout_s: float = 5.0) -> None:
    """A TCP connect to the head's port first: ray.init waits minutes on an address where nothing listens."""
    host, sep, port = address.rpartition(":")
    if not sep or not host or not port.isdigit():
        raise RayBackendError(f"--ray-address {address}: give host:port of the cluster's head (the --port of "
                              "`ray start --head`), or local")
    try:
        socket.create_connection((host, int(port)), timeout=timeout_s).close()
    except OSError as err:
        raise RayBackendError(f"--ray-address {address}: nothing answers there ({err.strerror or err}); start the cluster "
                              "with `ray start --head --port PORT` or pass --ray-address local") from None


def remote_options(collector_cpus: float) -> dict:
    """Actor options for RayCollector's ``remote_configs``: the CPUs asked for, no memory reservation."""
    return {"num_cpus": collector_cpus}


class WeightPush:
    """Send the learner's policy weights to every collector actor of a ``RayCollector`` and verify them.

    module: the learner's policy, the module the collector was built with (the actors hold copies of it).
    """

    def __init__(self, collector, module: torch.nn.Module, policy_attr: str = "policy"):
        self.collector, self.module, self.policy_attr = collector, module, policy_attr
        self.pushes = 0

    def __call__(self) -> int:
        """Push and verify; returns the number of actors checked. Raises RayBackendError on a failure."""
        import ray
        from tensordict import TensorDict

        td = TensorDict.from_module(self.module).data.apply(lambda t: t.detach().to("cpu", copy=True).contiguous())
        w = self.module.state_dict()
        ref = ray.put(td)
        actors = list(self.collector.remote_collectors)
        try:
            ray.get([c.update_policy_weights_.remote(policy_weights=ref) for c in actors])
            remote = ray.get([c.get_distant_attr.remote(self.policy_attr) for c in actors])
        except ray.exceptions.RayError as err:
            raise RayBackendError(f"weight push {self.pushes + 1}: a collector actor failed: {actor_message(err)}") from None
        for i, pol in enumerate(remote):
            theirs = pol.state_dict()
            bad = [k for k, v in w.items() if k not in theirs or not torch.equal(theirs[k].to(v.dtype), v.cpu())]
            if bad:
                raise RayBackendError(f"weight push {self.pushes + 1}: actor {i} holds other weights than the learner "
                                      f"({len(bad)} of {len(w)} tensors differ, e.g. {bad[0]})")
        self.pushes += 1
        return len(actors)


def actor_message(err: BaseException) -> str:
    """The failing actor's own exception as one line: its type and message, without Ray's wrapping."""
    cause = getattr(err, "cause", None)
    if cause is not None and not isinstance(cause, type(err)):
        return f"{type(cause).__name__}: {str(cause).strip().splitlines()[-1] if str(cause).strip() else ''}".rstrip(": ")
    lines = [ln for ln in str(err).strip().splitlines() if ln.strip()]
    return lines[-1].strip() if lines else type(err).__name__
