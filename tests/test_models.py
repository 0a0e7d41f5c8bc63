import numpy as np
import pytest

from delaysync import Agent, Exosystem, ModelError


def test_shapes_and_entries_are_checked_with_the_matrix_named():
    with pytest.raises(ModelError, match=r"agent\.A must be square"):
        Agent(np.ones((2, 3)), np.ones((2, 1)), np.ones((1, 2)))
    with pytest.raises(ModelError, match=r"agent\.B has 3 rows, expected 2"):
        Agent(np.eye(2), np.ones((3, 1)), np.ones((1, 2)))
    with pytest.raises(ModelError, match=r"agent\.C has 3 columns, expected 2"):
        Agent(np.eye(2), np.ones((2, 1)), np.ones((1, 3)))
    with pytest.raises(ModelError, match=r"agent\.A has non-finite"):
        Agent([[np.nan, 0], [0, 1]], np.ones((2, 1)), np.ones((1, 2)))
    with pytest.raises(ModelError, match=r"agent\.Cm has 3 columns"):
        Agent(np.eye(2), np.ones((2, 1)), np.ones((1, 2)), Cm=np.ones((1, 3)))
    with pytest.raises(ModelError, match=r"exosystem\.x0 has 2 entries, expected 3"):
        Exosystem(np.eye(3), np.ones((1, 3)), [1, 2])


def test_assumption1_violations_name_the_matrix():
    with pytest.raises(ModelError, match=r"agent\.A has eigenvalues outside the closed unit disc"):
        Agent([[1.2, 0], [0, 0.5]], [[1], [1]], [[1, 1]]).check_homogeneous()
    # mode at 1 not reachable: not stabilizable
    with pytest.raises(ModelError, match=r"\(agent\.A, agent\.B\) is not stabilizable"):
        Agent([[1.0, 0], [0, 0.5]], [[0], [1]], [[1, 1]]).check_homogeneous()
    # unstable-ish mode (on the circle) not seen: not detectable
    with pytest.raises(ModelError, match=r"\(agent\.A, agent\.C\) is not detectable"):
        Agent([[1.0, 0], [0, 0.5]], [[1], [1]], [[0, 1]]).check_homogeneous()
    # a stable unobservable mode is fine (detectable)
    Agent([[1.0, 0], [0, 0.5]], [[1], [1]], [[1, 0]]).check_homogeneous()
    # eigenvalues on the unit circle are allowed, including -1 and a Jordan block at 1
    Agent([[1.0, 1], [0, 1]], [[0], [1]], [[1, 0]]).check_homogeneous()
    Agent([[-1.0]], [[1]], [[1]]).check_homogeneous()


def test_exosystem_must_match_identical_agents():
    a = Agent(np.eye(2), np.eye(2), [[1, 0]])
    with pytest.raises(ModelError, match=r"exosystem\.A differs from agent\.A"):
        Exosystem(2 * np.eye(2) * 0.5 + [[0, 0.1], [0, 0]], [[1, 0]], [1, 1]).check_matches(a)
    with pytest.raises(ModelError, match=r"exosystem\.C differs from agent\.C"):
        Exosystem(np.eye(2), [[0, 1]], [1, 1]).check_matches(a)


def test_exosystem_trajectory():
    ex = Exosystem([[0, 1], [-1, 0]], [[1, 0]], [1, 0])
    tr = ex.trajectory(0, 5)
    assert np.allclose(tr[4], [1, 0]) and np.allclose(tr[1], [0, -1])
    assert np.allclose(ex.trajectory(3, 5), tr[3:5])
