"""Bodies of spawned learner ranks for tests/agents/test_learners.py (importable by the spawned processes)."""
import json
from pathlib import Path

import torch


def _net():
    from agents.nets import CriticNet

    return CriticNet((10, 10, 10), width=4, hidden=8, channels_last=True)


def _batch(n=32):
    g = torch.Generator().manual_seed(5)
    return torch.randint(0, 10, (n, 10, 10), generator=g), torch.randint(2, 6, (n, 3), generator=g), torch.rand(n, 1, generator=g)


def _grads(net, h, b, y):
    net.zero_grad(set_to_none=True)
    torch.nn.functional.mse_loss(net(h, b), y).backward()
    return [p.grad.clone() for p in net.parameters()]


def grads_and_sync(out: str, group) -> None:
    """Each rank starts from its own nets, takes rank 0's, averages the gradients of its half of one batch and
    compares them with the whole batch's gradient; then one rank's nets are changed and check_in_sync must fail."""
    from agents.learners import LearnersError

    torch.manual_seed(100 + group.rank)  # different nets on each rank before the broadcast
    net = _net()
    params = list(net.parameters())
    group.broadcast_(params)
    h, b, y = _batch()
    whole = _grads(net, h, b, y)
    half = slice(group.rank * 16, (group.rank + 1) * 16)
    _grads(net, h[half], b[half], y[half])
    group.average_grads_(params)
    err = max(float((p.grad - w).abs().max()) for p, w in zip(params, whole))
    same = group.check_in_sync(params)
    with torch.no_grad():
        if group.rank == 1:
            params[-1].add_(1e-6)
    try:
        group.check_in_sync(params)
        caught = ""
    except LearnersError as e:
        caught = str(e)
    Path(out, f"rank{group.rank}.json").write_text(json.dumps({"err": err, "same": same, "caught": caught,
                                                               "first": float(params[0].detach().sum())}))
