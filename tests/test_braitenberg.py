"""The Braitenberg type-3c avoidance reflex (thesis §6.2)."""

import numpy as np

from khepera.braitenberg import DEFAULT_WEIGHTS, avoidance


def reading(**lit):
    p = np.full(8, 20.0)  # sensor noise floor: free space
    for k, v in lit.items():
        p[int(k[1:])] = v
    return p


def test_zero_in_free_space():
    assert avoidance(reading()).tolist() == [0.0, 0.0]


def test_turns_right_away_from_an_obstacle_on_the_left():
    left, right = avoidance(reading(s0=800, s1=600))
    assert left > right  # left wheel faster: clockwise, away from the left


def test_turns_left_away_from_an_obstacle_on_the_right():
    left, right = avoidance(reading(s4=600, s5=800))
    assert right > left


def test_backs_off_an_obstacle_dead_ahead():
    left, right = avoidance(reading(s2=900, s3=900))
    assert left < 0 and right < 0 and abs(left - right) < 1e-9


def test_moves_forward_from_an_obstacle_behind():
    left, right = avoidance(reading(s6=900, s7=900))
    assert left > 0 and right > 0


def test_avoidance_is_the_numpy_formula_bit_for_bit():
    # avoidance evaluates only the lit sensors on Python floats: the same numbers as the
    # formula on the whole array
    rng = np.random.default_rng(3)
    other = rng.normal(size=(8, 2))
    for _ in range(3000):
        p = np.where(rng.random(8) < 0.6, 0, rng.integers(0, 1024, 8)).astype(float)
        threshold = float(rng.choice([100.0, 0.0, 250.5]))
        weights = DEFAULT_WEIGHTS if rng.random() < 0.5 else other
        if p.max() <= threshold:
            want = np.zeros(2)
        else:
            act = np.minimum(np.maximum((p - threshold) / (1023.0 - threshold), 0.0), 1.0)
            want = 1.5 * (act @ weights)
        got = avoidance(p, weights, gain=1.5, threshold=threshold)
        assert got.tobytes() == want.tobytes()
