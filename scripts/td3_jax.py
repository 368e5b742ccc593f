"""JAX reference of hugdrl's TD3 update, for `hugdrl bench td3`.

The networks, batch, optimiser and update of scripts/td3_pytorch.py (and so
of rl/src/td3.rs), written as CleanRL's JAX TD3 is: pure functions of the
parameters, each step one `jax.jit` (the critic step; and every second
update the critic, actor and Polyak steps fused in one). Adam is written out
(optax's update, without the dependency). Prints one JSON line:
{"case": ..., "ms_per_update": ...}. Random data: only the time counts.

Usage: python td3_jax.py --case mlp|cnn --updates N [--threads 1]

--threads 1 keeps XLA's CPU backend on one thread; without it, XLA uses
every core.
"""

import argparse
import json
import os
import sys
import time


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--case", choices=["mlp", "cnn"], required=True)
    ap.add_argument("--updates", type=int, default=200)
    ap.add_argument("--threads", type=int, default=0)
    a = ap.parse_args()
    if a.threads == 1:
        os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "")
                                   + " --xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1")
    os.environ.setdefault("JAX_PLATFORMS", "cpu")
    import jax
    import jax.numpy as jnp

    key = jax.random.PRNGKey(0)

    def dense(key, i, o):
        # PyTorch's default initialisation: U(-1/sqrt(i), 1/sqrt(i)).
        k1, k2 = jax.random.split(key)
        b = 1.0 / (i ** 0.5)
        return {"w": jax.random.uniform(k1, (i, o), minval=-b, maxval=b),
                "b": jax.random.uniform(k2, (o,), minval=-b, maxval=b)}

    def conv(key, cin, cout, k):
        k1, k2 = jax.random.split(key)
        b = 1.0 / ((cin * k * k) ** 0.5)
        return {"w": jax.random.uniform(k1, (cout, cin, k, k), minval=-b, maxval=b),
                "b": jax.random.uniform(k2, (cout,), minval=-b, maxval=b)}

    def mlp_init(key, sizes):
        keys = jax.random.split(key, len(sizes) - 1)
        return [dense(k, i, o) for k, i, o in zip(keys, sizes[:-1], sizes[1:])]

    def mlp_apply(p, x):
        for layer in p[:-1]:
            x = jax.nn.relu(x @ layer["w"] + layer["b"])
        return x @ p[-1]["w"] + p[-1]["b"]

    def pool(x):
        return jax.lax.reduce_window(x, -jnp.inf, jax.lax.max, (1, 1, 2, 2), (1, 1, 2, 2), "VALID")

    def conv_apply(c, x):
        y = jax.lax.conv_general_dilated(x, c["w"], (1, 1), "VALID", dimension_numbers=("NCHW", "OIHW", "NCHW"))
        return y + c["b"][None, :, None, None]

    n = 128
    k = jax.random.split(key, 8)
    if a.case == "mlp":
        obs_shape, flat = (27,), 27
        actor = {"mlp": mlp_init(k[0], [27, 64, 64, 1])}
        critic_sizes = [28, 256, 256, 1]

        def actor_apply(p, s):
            return 0.5 + 0.5 * jnp.tanh(mlp_apply(p["mlp"], s))
    else:
        obs_shape, flat = (1, 45, 80), 3600
        actor = {"c1": conv(k[0], 1, 6, 6), "c2": conv(k[1], 6, 16, 6), "mlp": mlp_init(k[2], [1792, 256, 128, 64, 1])}
        critic_sizes = [3601, 256, 256, 256, 1]

        def actor_apply(p, s):
            x = pool(jax.nn.relu(conv_apply(p["c1"], s)))
            x = pool(jax.nn.relu(conv_apply(p["c2"], x)))
            return 0.5 + 0.5 * jnp.tanh(mlp_apply(p["mlp"], x.reshape(x.shape[0], -1)))

    critics = (mlp_init(k[3], critic_sizes), mlp_init(k[4], critic_sizes))
    gamma, tau, lr_a, lr_q = 0.95, 0.001, 5e-4, 2e-4
    tm = jax.tree_util.tree_map

    def adam(p, g, st, lr, b1=0.9, b2=0.999, eps=1e-8):
        m, v, t = st
        t = t + 1
        m = tm(lambda m, g: b1 * m + (1 - b1) * g, m, g)
        v = tm(lambda v, g: b2 * v + (1 - b2) * g * g, v, g)
        c1, c2 = 1 - b1 ** t, 1 - b2 ** t
        p = tm(lambda p, m, v: p - lr * (m / c1) / (jnp.sqrt(v / c2) + eps), p, m, v)
        return p, (m, v, t)

    def zeros(p):
        return (tm(jnp.zeros_like, p), tm(jnp.zeros_like, p), 0.0)

    s = jax.random.uniform(k[5], (n,) + obs_shape)
    s2 = jax.random.uniform(k[6], (n,) + obs_shape)
    kk = jax.random.split(k[7], 4)
    act = jax.random.uniform(kk[0], (n, 1))
    r = jax.random.normal(kk[1], (n, 1))
    nd = (jax.random.uniform(kk[2], (n, 1)) > 0.05).astype(jnp.float32)
    human = (jax.random.uniform(kk[3], (n, 1)) > 0.7).astype(jnp.float32)

    def critic_step(state, key):
        actor, actor_t, critics, critics_t, opt_a, opt_q = state
        eps = jnp.clip(jax.random.normal(key, (n, 1)) * 0.2, -0.5, 0.5)
        a2 = jnp.clip(actor_apply(actor_t, s2) + eps, 0.0, 1.0)
        s2a = jnp.concatenate([s2.reshape(n, flat), a2], 1)
        y = r + gamma * nd * jnp.minimum(mlp_apply(critics_t[0], s2a), mlp_apply(critics_t[1], s2a))
        sa = jnp.concatenate([s.reshape(n, flat), act], 1)

        def loss(c):
            return jnp.mean((mlp_apply(c[0], sa) - y) ** 2) + jnp.mean((mlp_apply(c[1], sa) - y) ** 2)

        critics, opt_q = adam(critics, jax.grad(loss)(critics), opt_q, lr_q)
        return (actor, actor_t, critics, critics_t, opt_a, opt_q)

    def full_step(state, key):
        actor, actor_t, critics, critics_t, opt_a, opt_q = critic_step(state, key)
        sf = s.reshape(n, flat)

        def loss(p):
            mu = actor_apply(p, s)
            # Hug-DRL's actor loss with a fixed omega (the cost is the same).
            return jnp.mean(-mlp_apply(critics[0], jnp.concatenate([sf, mu], 1)) + 1.5 * human * (act - mu) ** 2)

        actor, opt_a = adam(actor, jax.grad(loss)(actor), opt_a, lr_a)
        polyak = lambda t, p: (1 - tau) * t + tau * p
        return (actor, tm(polyak, actor_t, actor), critics, tm(polyak, critics_t, critics), opt_a, opt_q)

    critic_step = jax.jit(critic_step)
    full_step = jax.jit(full_step)
    state = (actor, actor, critics, critics, zeros(actor), zeros(critics))
    keys = jax.random.split(jax.random.PRNGKey(1), 10 + a.updates)

    def update(state, i):
        return (full_step if i % 2 == 1 else critic_step)(state, keys[i])

    for i in range(10):
        state = update(state, i)
    jax.block_until_ready(state)
    t0 = time.perf_counter()
    for i in range(10, 10 + a.updates):
        state = update(state, i)
    jax.block_until_ready(state)
    dt = (time.perf_counter() - t0) / a.updates
    print(json.dumps({"case": a.case, "ms_per_update": dt * 1e3, "threads": a.threads or os.cpu_count(),
                      "jax": jax.__version__}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
