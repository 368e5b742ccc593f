"""PyTorch reference of hugdrl's TD3 update, for `hugdrl bench td3`.

The same networks, batch, optimiser and update as rl/src/td3.rs:
actor MLP 27 -> 64 -> 64 -> 1 (or the paper's CNN on 1x45x80), twin critics
on [s, a] (256, 256 for the vector; 256, 256, 256 on the flattened image),
Adam, batch 128, clipped double-Q target with smoothing noise, actor and
Polyak updates every second critic update. Prints one JSON line per case:
{"case": ..., "ms_per_update": ...}. Random data: only the time counts.

Usage: python td3_pytorch.py --case mlp|cnn --updates N [--threads T] [--compile]

--compile wraps the five networks in torch.compile (the optimiser and the
Polyak step stay eager); set OMP_WAIT_POLICY=passive in the environment to
stop OpenMP's threads spinning between operations (they slow a busy machine).
"""

import argparse
import json
import time

import torch
from torch import nn


def mlp(sizes, out_tanh=False):
    layers = []
    for a, b in zip(sizes[:-2], sizes[1:-1]):
        layers += [nn.Linear(a, b), nn.ReLU()]
    layers.append(nn.Linear(sizes[-2], sizes[-1]))
    return nn.Sequential(*layers)


class CnnActor(nn.Module):
    def __init__(self):
        super().__init__()
        self.body = nn.Sequential(
            nn.Conv2d(1, 6, 6), nn.ReLU(), nn.MaxPool2d(2),
            nn.Conv2d(6, 16, 6), nn.ReLU(), nn.MaxPool2d(2),
            nn.Flatten(), nn.Linear(1792, 256), nn.ReLU(), nn.Linear(256, 128), nn.ReLU(),
            nn.Linear(128, 64), nn.ReLU(), nn.Linear(64, 1))

    def forward(self, x):
        return self.body(x)


class Actor(nn.Module):
    def __init__(self, body):
        super().__init__()
        self.body = body

    def forward(self, s):
        return 0.5 + 0.5 * torch.tanh(self.body(s))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--case", choices=["mlp", "cnn"], required=True)
    ap.add_argument("--updates", type=int, default=200)
    ap.add_argument("--threads", type=int, default=0)
    ap.add_argument("--compile", action="store_true")
    a = ap.parse_args()
    if a.threads > 0:
        torch.set_num_threads(a.threads)
    torch.manual_seed(0)
    n = 128
    if a.case == "mlp":
        obs_shape, flat = (27,), 27
        actor = Actor(mlp([27, 64, 64, 1]))
        critic_sizes = [28, 256, 256, 1]
    else:
        obs_shape, flat = (1, 45, 80), 3600
        actor = Actor(CnnActor())
        critic_sizes = [3601, 256, 256, 256, 1]
    q1, q2 = mlp(critic_sizes), mlp(critic_sizes)
    import copy
    actor_t, q1_t, q2_t = copy.deepcopy(actor), copy.deepcopy(q1), copy.deepcopy(q2)
    opt_a = torch.optim.Adam(actor.parameters(), lr=5e-4)
    opt_q = torch.optim.Adam(list(q1.parameters()) + list(q2.parameters()), lr=2e-4)
    # The optimisers and the Polyak step hold the parameters; compiling wraps
    # the same modules, so they share them.
    f_actor, f_q1, f_q2, f_actor_t, f_q1_t, f_q2_t = actor, q1, q2, actor_t, q1_t, q2_t
    if a.compile:
        f_actor, f_q1, f_q2, f_actor_t, f_q1_t, f_q2_t = (
            torch.compile(m) for m in (actor, q1, q2, actor_t, q1_t, q2_t))
    s = torch.rand((n,) + obs_shape)
    s2 = torch.rand((n,) + obs_shape)
    act = torch.rand(n, 1)
    r = torch.randn(n, 1)
    nd = (torch.rand(n, 1) > 0.05).float()
    human = (torch.rand(n, 1) > 0.7).float()
    gamma, tau = 0.95, 0.001

    def update(k):
        with torch.no_grad():
            eps = (torch.randn(n, 1) * 0.2).clamp(-0.5, 0.5)
            a2 = (f_actor_t(s2) + eps).clamp(0.0, 1.0)
            s2f = s2.reshape(n, flat)
            qn = torch.min(f_q1_t(torch.cat([s2f, a2], 1)), f_q2_t(torch.cat([s2f, a2], 1)))
            y = r + gamma * nd * qn
        sf = s.reshape(n, flat)
        sa = torch.cat([sf, act], 1)
        loss = ((f_q1(sa) - y) ** 2).mean() + ((f_q2(sa) - y) ** 2).mean()
        opt_q.zero_grad()
        loss.backward()
        opt_q.step()
        if k % 2 == 1:
            mu = f_actor(s)
            # Hug-DRL's actor loss with a fixed omega (the cost is the same).
            la = (-f_q1(torch.cat([sf, mu], 1)) + 1.5 * human * (act - mu) ** 2).mean()
            opt_a.zero_grad()
            la.backward()
            opt_a.step()
            with torch.no_grad():
                for net, tgt in ((actor, actor_t), (q1, q1_t), (q2, q2_t)):
                    for p, pt in zip(net.parameters(), tgt.parameters()):
                        pt.mul_(1 - tau).add_(tau * p)

    for k in range(10):
        update(k)
    t0 = time.perf_counter()
    for k in range(a.updates):
        update(k)
    dt = (time.perf_counter() - t0) / a.updates
    print(json.dumps({"case": a.case, "ms_per_update": dt * 1e3, "threads": torch.get_num_threads(),
                      "torch": torch.__version__, "compile": a.compile}))


if __name__ == "__main__":
    main()
