"""The morphology contract of docs/contracts.md."""

import math
import re

import numpy as np
import pytest

from morphgym import DELTA_RANGES, LINKS, Morphology, MorphologyError


def test_links_and_ranges_are_the_papers():
    """LINKS and DELTA_RANGES match the paper's optimisation space."""
    assert LINKS == ("torso", "shoulder", "bicep", "elbow", "forearm", "wrist", "gripper")
    assert DELTA_RANGES == {
        "torso": (-0.3, 0.3),
        "shoulder": (0.0, 0.3),
        "bicep": (-0.05, 0.4),
        "elbow": (-0.05, 0.3),
        "forearm": (-0.2, 0.3),
        "wrist": (0.0, 0.2),
        "gripper": (-0.05, 0.2),
    }


def test_human_is_all_zeros():
    """The human-expert design is the zero vector."""
    np.testing.assert_array_equal(Morphology.human().to_array(), np.zeros(7))


def test_builds_from_sequence_dict_and_morphology():
    """A sequence, a dict by link name and a Morphology give the same value."""
    values = [0.1, 0.2, 0.3, 0.1, -0.1, 0.05, 0.0]
    a = Morphology.from_any(values)
    b = Morphology.from_any(dict(zip(LINKS, values)))
    assert a == b == Morphology.from_any(a)
    np.testing.assert_allclose(a.to_array(), values)
    assert Morphology.from_any({"bicep": 0.2}).bicep == 0.2


@pytest.mark.parametrize("link", LINKS)
@pytest.mark.parametrize("side", [0, 1])
def test_out_of_range_names_link_and_range(link, side):
    """A delta past either end raises ValueError naming the link and its range."""
    lo, hi = DELTA_RANGES[link]
    bad = lo - 0.01 if side == 0 else hi + 0.01
    with pytest.raises(ValueError, match=rf"{link} delta .* outside its range \[{lo:g}, {hi:g}\]"):
        Morphology(**{link: bad})


@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf])
def test_non_finite_rejected(value):
    """NaN and inf are rejected with the link named."""
    with pytest.raises(MorphologyError, match="elbow"):
        Morphology(elbow=value)


def test_wrong_length_and_unknown_link():
    """Wrong length and unknown link names raise ValueError that say what is expected."""
    with pytest.raises(ValueError, match="needs 7 deltas"):
        Morphology.from_any([0.0] * 6)
    with pytest.raises(ValueError, match=r"unknown link name.*'elbo'"):
        Morphology.from_any({"elbo": 0.1})
    with pytest.raises(ValueError, match="string"):
        Morphology.from_any("human")


def test_sample_is_in_range_and_seeded():
    """Samples lie in every range and repeat for the same seed."""
    a = [Morphology.sample(np.random.default_rng(7)) for _ in range(2)]
    assert a[0] == a[1]
    for m in [Morphology.sample(np.random.default_rng(s)) for s in range(50)]:
        for link, (lo, hi) in DELTA_RANGES.items():
            assert lo <= getattr(m, link) <= hi


def test_frozen():
    """A Morphology cannot be changed in place."""
    with pytest.raises(AttributeError):
        Morphology().torso = 0.1  # type: ignore[misc]


@pytest.mark.parametrize(
    "value", [[0.1] * 7, np.zeros(7), {"bicep": 0.2}, Morphology(bicep=0.2)], ids=type
)
def test_positional_design_points_to_from_any(value):
    """Morphology(<a whole design>) names the value and points to Morphology.from_any."""
    with pytest.raises(
        MorphologyError,
        match=rf"^Morphology\(\.\.\.\) takes one delta \[m\] per link as a keyword .* got "
        rf"torso={re.escape(repr(value))}; for a sequence of 7 numbers, a dict or another "
        r"Morphology use Morphology\.from_any\(\.\.\.\)$",
    ):
        Morphology(value)  # type: ignore[arg-type]
