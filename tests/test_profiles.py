"""Performance profiles: the fraction above each threshold by hand, the band around it, the committed runs' scores."""

from pathlib import Path

import numpy as np
import pytest

from train.profiles import parse_algorithm, profile, profile_band, success_scores


def test_the_profile_is_the_fraction_of_scores_strictly_above_each_threshold():
    scores = np.array([[0.2, 0.9, 1.0], [0.5, 0.9, 0.0]])  # 2 runs x 3 conditions
    np.testing.assert_array_equal(profile(scores, [0.0, 0.2, 0.5, 0.9, 1.0]), [5 / 6, 4 / 6, 3 / 6, 1 / 6, 0.0])


def test_the_band_holds_the_profile_and_collapses_when_every_run_agrees():
    rng = np.random.default_rng(3)
    scores = rng.random((5, 4))
    taus = np.linspace(0, 1, 11)
    lo, hi = profile_band(scores, taus, reps=2000)
    point = profile(scores, taus)
    assert np.all(lo <= point + 1e-12) and np.all(point <= hi + 1e-12)
    assert np.any(hi - lo > 0)  # runs that differ give a band of some width
    same = np.tile(scores[:1], (5, 1))  # every run the same: every resample is the same matrix
    lo, hi = profile_band(same, taus, reps=200)
    np.testing.assert_array_equal(lo, profile(same, taus))
    np.testing.assert_array_equal(hi, profile(same, taus))


def test_bad_scores_and_algorithm_texts_are_refused_naming_the_field():
    with pytest.raises(ValueError, match=r"scores: expected a \(runs, tasks\) matrix"):
        profile(np.zeros(3), [0.5])
    with pytest.raises(ValueError, match="algorithm: expected NAME=FOLDER:RUN"):
        parse_algorithm("results/dagger")
    assert parse_algorithm("A b=results/dagger:seed0,seed1") == ("A b", Path("results/dagger"), ["seed0", "seed1"])


def test_the_committed_dagger_runs_score_their_held_out_successes():
    scores = success_scores(Path("results/dagger"), ["seed0", "seed1", "seed2"], ["heldout"])
    np.testing.assert_allclose(scores[:, 0], [0.92, 0.91, 0.93])  # RUNS.md: 92, 91, 93 of 100
    with pytest.raises(ValueError, match="has no episode line"):
        success_scores(Path("results/dagger"), ["rounds.png"], ["heldout"])
