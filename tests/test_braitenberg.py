"""The Braitenberg type-3c avoidance reflex (thesis §6.2)."""

import numpy as np

from khepera.braitenberg import avoidance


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
