"""Time of impact and responses against a naive quadratic solve, including the awkward values."""
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from particle_sim.core.collisions.contact import (
    AT_REST_SPEED2,
    NEVER,
    face_time,
    pair_response,
    time_of_impact,
    wall_time,
)


def naive_toi(r, v, sigma):
    """Smallest root of |r + s v| = sigma by the textbook formula (cancels near contact); none at speeds whose
    square underflows (it would come after 1e150 s, from digits lost)."""
    a, b, c = v @ v, 2 * r @ v, r @ r - sigma ** 2
    if a < AT_REST_SPEED2 or r @ v >= 0:
        return math.inf
    disc = b * b - 4 * a * c
    if disc <= 0:
        return math.inf
    return max((-b - math.sqrt(disc)) / (2 * a), 0.0)


finite = st.floats(-10, 10, allow_nan=False)


@settings(max_examples=300, deadline=None)
@given(st.lists(finite, min_size=6, max_size=6), st.floats(0.01, 2.0))
def test_time_of_impact_matches_the_quadratic_and_lands_on_contact(values, sigma):
    r, v = np.array(values[:3]), np.array(values[3:])
    t = time_of_impact(*r, *v, sigma)
    expected = naive_toi(r, v, sigma)
    if math.isinf(expected):
        assert t == NEVER or t < 1e-9 or abs(np.linalg.norm(r + t * v) - sigma) < 1e-9 * max(1.0, sigma)
        return
    assert t == pytest.approx(expected, rel=1e-7, abs=1e-12)
    if t > 0:
        assert np.linalg.norm(r + t * v) == pytest.approx(sigma, rel=1e-9)


def test_a_speed_whose_square_underflows_never_meets_anything():
    """v.v of 4.8e-163 m/s underflows to 0: the root's digits are gone (it gave 3.6e162 s, landing 2.25 sigma
    away, found by the property above); such a particle is at rest for any flight."""
    assert time_of_impact(-4.0, 0.0, 0.0, 4.847738533510729e-163, 0.0, 0.0, 1.0) == NEVER
    assert time_of_impact(-4.0, 0.0, 0.0, 1e-150, 0.0, 0.0, 1.0) == pytest.approx(3e150)


def test_receding_overlap_separates_and_approaching_overlap_collides_now():
    assert time_of_impact(0.05, 0, 0, 1, 0, 0, 0.1) == NEVER
    assert time_of_impact(0.05, 0, 0, -1, 0, 0, 0.1) == 0.0


def test_grazing_and_coincident_centres_give_no_event_and_no_nan():
    assert time_of_impact(0.0, 0.1, 0.0, -1.0, 0.0, 0.0, 0.1) == NEVER  # disc == 0: grazing
    assert time_of_impact(0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.1) == NEVER  # coincident centres
    vel = np.array([[1.0, 0, 0], [0.0, 0, 0]])
    assert not pair_response(vel, np.ones(2), 0, 1, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, np.full(2, -np.inf), 0.0)
    assert np.isfinite(vel).all()


def test_touching_pair_far_from_origin_keeps_precision():
    offset = 1e6
    r = np.array([0.1, 0.0, 0.0]) + offset - offset
    assert time_of_impact(*(r + [1e-3, 0, 0]), -1.0, 0.0, 0.0, 0.1) == pytest.approx(1e-3, rel=1e-6)


@pytest.mark.parametrize('speed', [1e-12, 1e-3, 1.0, 1e6])
def test_tiny_and_huge_speeds(speed):
    t = time_of_impact(1.0, 0.0, 0.0, -speed, 0.0, 0.0, 0.1)
    assert t == pytest.approx(0.9 / speed, rel=1e-12)


def test_equal_masses_exchange_normal_components():
    vel = np.array([[1.0, 0.3, 0.0], [-0.5, 0.0, 0.2]])
    pair_response(vel, np.ones(2), 0, 1, 0.1, 0.0, 0.0, 1.0, 0.0, 0.0, np.full(2, -np.inf), 0.0)
    np.testing.assert_allclose(vel, [[-0.5, 0.3, 0.0], [1.0, 0.0, 0.2]])


@pytest.mark.parametrize('v, wall, face', [(2.0, 2.5, 3.0), (-2.0, 1.5, 2.0), (0.0, NEVER, NEVER),
                                           (-0.0, NEVER, NEVER), (math.nan, NEVER, NEVER)])
def test_wall_and_face_times_chosen_by_selects_keep_their_cases(v, wall, face):
    """Walls at 0 and 10, a sphere of radius 1 at x = 4: its surface meets the wall ahead, its centre the face;
    no speed, or a NaN one, meets neither."""
    assert wall_time(4.0, v, 1.0, 0.0, 10.0) == wall and face_time(4.0, v, 0.0, 10.0) == face


def test_a_sphere_past_its_wall_meets_it_now():
    assert wall_time(0.5, -2.0, 1.0, 0.0, 10.0) == 0.0
