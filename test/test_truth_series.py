"""The ground truth in batches (plant/ground_truth_series): rows survive the layout exactly; a wrong one is refused."""

import numpy as np
import pytest

from flexarm_ros.truth_series import COLUMNS, MAX_EXACT_NS, SeriesError, TruthBatcher, layout_of, rows_from


def rows_of(n, start_ns=0):
    t = start_ns + 5_000_000 * np.arange(n)
    return [(int(ti), 0.1 * i, -0.01 * i, 1.0 / (i + 1), 2.0 ** -i, 12.0 - i) for i, ti in enumerate(t)]


def test_given_a_batch_of_three_when_seven_rows_arrive_then_two_full_batches_go_out_and_the_rest_on_flush():
    batcher = TruthBatcher(3)
    out = [batcher.add(*row) for row in rows_of(7)]
    assert [o is not None for o in out] == [False, False, True, False, False, True, False]
    rest = batcher.flush()
    assert np.array_equal(np.vstack([out[2], out[5], rest]), np.array(rows_of(7), dtype=float))
    assert batcher.flush() is None  # nothing left twice


def test_given_stamps_of_a_long_run_then_they_travel_as_float64_to_the_nanosecond():
    # 3 days of simulated time at 5 ms + 1 ns: far beyond any run, still below 2**53 ns
    start = 3 * 86400 * 10**9 + 1
    batch = TruthBatcher(4)
    sent = [batch.add(*row) for row in rows_of(4, start)][-1]
    (label0, n, s0), (label1, m, s1) = layout_of(sent)
    received = rows_from(layout_of(sent), 0, sent.ravel().tolist())
    assert [int(t) for t in received[:, 0]] == [r[0] for r in rows_of(4, start)]
    assert (label0, n, s0, m, s1) == ("step", 4, 4 * len(COLUMNS), len(COLUMNS), len(COLUMNS))
    assert label1.split(",") == list(COLUMNS)


def test_given_a_stamp_beyond_float64s_exact_range_then_the_batcher_refuses_it():
    with pytest.raises(ValueError, match="2\\*\\*53"):
        TruthBatcher(1).add(MAX_EXACT_NS, 0.0, 0.0, 0.0, 0.0, 0.0)


@pytest.mark.parametrize("layout, offset, size, problem", [
    ([("step", 2, 12)], 0, 12, "layout must be"),
    ([("step", 2, 12), ("t_ns,theta_rad", 6, 6)], 0, 12, "layout must be"),
    ([("step", 2, 12), (",".join(COLUMNS), 6, 5)], 0, 12, "strides"),
    ([("step", 2, 10), (",".join(COLUMNS), 6, 6)], 0, 12, "strides"),
    ([("step", 2, 12), (",".join(COLUMNS), 6, 6)], 1, 12, "data_offset"),
    ([("step", 2, 12), (",".join(COLUMNS), 6, 6)], 0, 11, "data holds 11 values"),
])
def test_given_a_series_message_that_contradicts_the_documented_layout_then_it_is_refused_naming_why(
        layout, offset, size, problem):
    with pytest.raises(SeriesError, match=problem):
        rows_from(layout, offset, [0.0] * size)
