"""What the backend and resume tests compare: two run records that must be the same run."""

import numpy as np


def assert_same_record(a, b) -> None:
    """Every array bit for bit but the clock (``wall_time``), the finals, the configs, the seed
    and the landscape's final state; how the run was evaluated (``run``) may differ."""
    assert sorted(a.arrays) == sorted(b.arrays)
    for name in a.arrays:
        if name != "wall_time":
            np.testing.assert_array_equal(a.arrays[name], b.arrays[name], err_msg=name, strict=True)
    np.testing.assert_equal((a.final_fitness, a.final_expected_fitness), (b.final_fitness, b.final_expected_fitness))
    assert ((a.landscape, a.optimizer, a.seed, a.landscape_state)
            == (b.landscape, b.optimizer, b.seed, b.landscape_state))
