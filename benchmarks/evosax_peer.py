"""What the benchmarks that run evosax + gymnax as the peer share: the policy layout between
sigmascope's vectors and evosax's flax MLP, and OpenAI-ES run as evosax's examples run it.

It runs in the peer's interpreter (``.venv-gymnax``), so it imports JAX, optax and evosax only
(inside the functions: sigmascope's side imports the layout helpers too).
"""

from __future__ import annotations

import itertools


def flax_params(theta, sizes):
    """sigmascope's policy vector (per layer W (out, in) row-major, then b) for layer ``sizes``
    as evosax's MLP parameters (flax Dense: kernel (in, out) = W^T, bias)."""
    offset, tree = 0, {}
    for index, (fan_in, fan_out) in enumerate(itertools.pairwise(sizes)):
        weights = theta[offset:offset + fan_in * fan_out].reshape(fan_out, fan_in)
        offset += fan_in * fan_out
        tree[f"Dense_{index}"] = {"kernel": weights.T.copy(), "bias": theta[offset:offset + fan_out].copy()}
        offset += fan_out
    return {"params": tree}


def ours_layout(tree):
    """The inverse of ``flax_params``."""
    import numpy as np

    layers = tree["params"]
    pieces = []
    for index in range(len(layers)):
        layer = layers[f"Dense_{index}"]
        pieces += [np.asarray(layer["kernel"], float).T.ravel(), np.asarray(layer["bias"], float)]
    return np.concatenate(pieces)


def open_es_runs(problem, solution, population: int, learning_rate: float, sigma: float, seeds, iterations: int):
    """evosax's ``Open_ES`` (antithetic, plain SGD, constant std, its centred ranks) on a
    ``GymnaxProblem``, ``jit(vmap over seeds)`` of a ``lax.scan`` of ask / ``problem.eval`` /
    tell (told -return: evosax minimizes), the mean evaluated in the same batch as the
    population. Returns (final means (a tree of (S, ...)), final returns (S,), per iteration
    (returns of the mean (S, T), mean return of the population (S, T))), ready."""
    import jax
    import jax.numpy as jnp
    import optax
    from evosax.algorithms import Open_ES

    es = Open_ES(population_size=population, solution=solution, use_antithetic_sampling=True,
                 optimizer=optax.sgd(learning_rate=learning_rate), std_schedule=optax.constant_schedule(sigma))
    params = es.default_params

    def one_run(seed):
        key, init_key, problem_key, final_key = jax.random.split(jax.random.key(seed), 4)
        state, problem_state = es.init(init_key, solution, params), problem.init(problem_key)

        def step(carry, key):
            state, problem_state = carry
            key_ask, key_eval, key_tell = jax.random.split(key, 3)
            candidates, state = es.ask(key_ask, state, params)
            batch = jax.tree.map(lambda m, p: jnp.concatenate([m[None], p]), es.get_mean(state), candidates)
            returns, problem_state, _ = problem.eval(key_eval, batch, problem_state)
            state, _ = es.tell(key_tell, candidates, -returns[1:], state, params)  # evosax minimizes
            return (state, problem_state), (returns[0], jnp.mean(returns[1:]))

        (state, problem_state), trace = jax.lax.scan(step, (state, problem_state), jax.random.split(key, iterations))
        final_mean = es.get_mean(state)
        final, _, _ = problem.eval(final_key, jax.tree.map(lambda m: m[None], final_mean), problem_state)
        return final_mean, final[0], trace

    result = jax.jit(jax.vmap(one_run))(jnp.asarray(seeds))
    return jax.block_until_ready(result)
