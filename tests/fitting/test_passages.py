"""Matching contacts to particle passages (residence rows), incl. repeated passages."""
import numpy as np

from fitting.machine_functions import _passages


class _Log:
    def __init__(self, res):
        self.res = res


def test_contacts_matched_to_the_passage_that_contains_them():
    res = {"id": np.array([1, 1, 2, 2]), "segment_index": np.array([0, 0, 0, 1]),
           "t_enter_s": np.array([0.0, 2.0, 0.0, 1.0]), "t_exit_s": np.array([1.0, 3.0, 1.0, np.nan])}
    c = {"id_i": np.array([1, 1, 1, 2, 2, 2, 3]), "segment_index": np.array([0, 0, 0, 0, 0, 1, 0]),
         "t_s": np.array([0.5, 2.5, 1.5, 0.2, 1.2, 5.0, 0.1])}
    got = _passages(_Log(res), c)
    # 1: first passage, second passage (repeated key), between passages; 2: inside, after the
    # exit, open passage (NaN exit); 3: no passage at all
    assert got.tolist() == [0, 1, -1, 2, -1, 3, -1]
