"""The recipe's update step gives the same losses as before the speed work.

`tests/data/update_golden.json` was recorded with the implementation of commit 3d87849 (see
`tests/_update_fixture.py`). Every optimisation since must reproduce those metrics for the same
seed and batch: same math, same random draws in the same order. The tolerance covers float
reassociation (fused Adam, batched critics) over a few updates, not a changed computation: a
different random draw or formula moves these losses by 1e-2 or more.
"""

import pytest
from _update_fixture import CASES, load_golden, recorded_updates

GOLDEN_VALUES = load_golden()  # the recorded metrics, under today's names


@pytest.mark.parametrize("case", sorted(CASES))
def test_update_matches_the_recorded_implementation(case):
    got, want = recorded_updates(case), GOLDEN_VALUES[case]
    assert len(got) == len(want)
    for step, (g, w) in enumerate(zip(got, want, strict=True)):
        assert sorted(g) == sorted(w), f"{case} update {step}: metric names changed"
        for key in w:
            assert g[key] == pytest.approx(w[key], rel=1e-4, abs=1e-5), (
                f"{case} update {step}: {key} = {g[key]}, recorded {w[key]}"
            )
