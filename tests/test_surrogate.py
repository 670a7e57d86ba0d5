"""The GP surrogate (mpsjax.surrogate) against functions known in closed form.

Reference: the analytic landscapes themselves — a quadratic in the design value with a level
shift that grows linearly in ln(l0_ref / l0), sampled with seeded Gaussian noise of known
variance; a surrogate that ignored the data, the noise or the levels would miss them."""
import numpy as np
import pytest

from mpsjax import surrogate

BOUNDS = (0.05, 0.30)


def landscape(h, l0):
    """Pa: a minimum at 0.22 m, 3000 Pa at l0 = 0.03, rising by 300 Pa per unit of ln(0.03 / l0)."""
    return 3000.0 + 4.0e4 * (h - 0.22) ** 2 + 300.0 * np.log(0.03 / l0)


def sample(heights, l0, seeds, noise, rng):
    h = np.repeat(heights, seeds)
    return h, np.full(h.shape, l0), landscape(h, l0) + rng.normal(0.0, noise, h.shape)


def test_fit_recovers_a_noisy_quadratic_and_its_minimiser():
    rng = np.random.default_rng(0)
    h, l, y = sample(np.linspace(*BOUNDS, 11), 0.03, 3, 30.0, rng)
    s = surrogate.fit(h, l, y, 30.0 ** 2, BOUNDS)
    grid = np.linspace(*BOUNDS, 26)
    mu, sd = surrogate.predict(s, grid, 0.03)
    truth = landscape(grid, 0.03)
    assert np.all(np.abs(mu - truth) < 3 * sd + 15.0), np.abs(mu - truth) / sd
    assert np.all(sd < 30.0)  # 33 members: the mean is known better than one member's noise
    am = surrogate.sample_argmin(s, grid, 0.03, n=500)
    assert abs(np.median(am) - 0.22) <= 0.02
    assert np.mean(np.abs(am - 0.22) <= 0.03) > 0.8


def test_a_finer_level_borrows_the_coarse_shape_and_learns_its_shift():
    rng = np.random.default_rng(1)
    hc, lc, yc = sample(np.linspace(*BOUNDS, 11), 0.03, 3, 30.0, rng)
    hf, lf, yf = sample(np.array([0.1, 0.2, 0.25]), 0.015, 2, 30.0, rng)  # three fine heights only
    s = surrogate.fit(np.r_[hc, hf], np.r_[lc, lf], np.r_[yc, yf], 30.0 ** 2, BOUNDS)
    grid = np.linspace(0.1, 0.28, 10)
    mu, sd = surrogate.predict(s, grid, 0.015)
    truth = landscape(grid, 0.015)
    assert np.all(np.abs(mu - truth) < 3 * sd + 30.0)
    assert abs(grid[np.argmin(mu)] - 0.22) <= 0.03  # the fine minimum sits where the coarse shape puts it
    # the fine level's shift (+208 Pa) is learned, not read as the coarse level
    assert np.mean(mu - landscape(grid, 0.03)) > 100.0
    # where only the coarse level was run, the fine prediction is less certain than the coarse one
    _, sd_c = surrogate.predict(s, grid, 0.03)
    assert np.all(sd >= sd_c - 1e-6)


def test_fit_needs_three_finite_members():
    with pytest.raises(ValueError, match="at least 3"):
        surrogate.fit([0.1, 0.2, 0.3], [0.03] * 3, [1.0, np.nan, 2.0], 1.0, BOUNDS)


BOUNDS_2D = [(0.20, 0.30), (0.24, 0.45)]


def bowl(x):
    """Pa over (height, length) m: a minimum at (0.26, 0.40), four times as steep in height's unit
    range as in length's (the ARD length scales must tell the two apart)."""
    u = (x[:, 0] - 0.26) / 0.10
    v = (x[:, 1] - 0.40) / 0.21
    return 3000.0 + 2000.0 * u ** 2 + 500.0 * v ** 2


def lattice_2d(nh=5, nl=8):
    H, L = np.meshgrid(np.linspace(*BOUNDS_2D[0], nh), np.linspace(*BOUNDS_2D[1], nl), indexing="ij")
    return np.stack([H.ravel(), L.ravel()], axis=1)


def test_two_parameters_fit_a_noisy_bowl_and_find_its_minimiser():
    rng = np.random.default_rng(2)
    grid = lattice_2d()
    x = np.repeat(grid, 2, axis=0)
    y = bowl(x) + rng.normal(0.0, 20.0, len(x))
    s = surrogate.fit(x, np.full(len(x), 0.02), y, 20.0 ** 2, BOUNDS_2D)
    assert len(s.hyper["lu"]) == 2
    fine = lattice_2d(11, 15)
    mu, sd = surrogate.predict(s, fine, 0.02)
    assert np.all(np.abs(mu - bowl(fine)) < 3 * sd + 15.0)
    am = surrogate.sample_argmin(s, fine, 0.02, n=500)
    assert np.all(np.abs(np.median(am, axis=0) - [0.26, 0.40]) <= [0.011, 0.05])
    con, prob = surrogate.credible_minimisers(s, grid, 0.02)
    assert abs(prob.sum() - 1.0) < 1e-9 and con[np.argmin(bowl(grid))]


def test_thompson_batch_votes_near_the_minimum_and_skips_what_was_run():
    rng = np.random.default_rng(3)
    grid = lattice_2d()
    run = np.zeros(len(grid), bool)
    run[[0, 7, 32, 39, 19, 20]] = True  # the corners and two cells in the middle
    x = np.repeat(grid[run], 2, axis=0)
    s = surrogate.fit(x, 0.02, bowl(x) + rng.normal(0.0, 20.0, len(x)), 20.0 ** 2, BOUNDS_2D)
    pick = surrogate.thompson_batch(s, grid, 0.02, 3, exclude=run)
    assert 1 <= len(pick) <= 3 and len(set(pick)) == len(pick) and not run[pick].any()
    # the picks sit nearer the true minimum than the average unrun cell does
    d = np.hypot((grid[:, 0] - 0.26) / 0.1, (grid[:, 1] - 0.40) / 0.21)
    assert d[pick].mean() < d[~run].mean()
    assert surrogate.thompson_batch(s, grid, 0.02, 3, exclude=np.ones(len(grid), bool)) == []


def test_padding_with_inert_members_leaves_the_fit_unchanged():
    rng = np.random.default_rng(4)
    h, l, y = sample(np.linspace(*BOUNDS, 7), 0.03, 2, 30.0, rng)  # 14 members, padded to 16
    grid = np.linspace(*BOUNDS, 11)
    a = surrogate.predict(surrogate.fit(h, l, y, 30.0 ** 2, BOUNDS), grid, 0.03)
    b = surrogate.predict(surrogate.fit(h, l, y, 30.0 ** 2, BOUNDS, pad=16), grid, 0.03)
    assert np.allclose(a[0], b[0], atol=1.0) and np.allclose(a[1], b[1], atol=1.0)  # Pa
