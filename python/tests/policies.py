"""Observation policies for the agent tests (imported by `python -m tender.agent --policy policies:...`)."""

import os

import numpy as np

from tender.agent import cruise


def logged_cruise(observations: np.ndarray) -> np.ndarray:
    """`cruise`, appending every worker's zero-range vector to `$TENDER_POLICY_LOG` (one line per call)."""
    assert not observations.flags.writeable, "the observations are a read-only view of the shared sample"
    with open(os.environ["TENDER_POLICY_LOG"], "a") as log:
        log.write(" ".join(f"{x:.6f}" for x in observations[:, :, :8].ravel()) + "\n")
    return cruise(observations)


def wrong_shape(observations: np.ndarray) -> np.ndarray:
    return np.zeros((1, 1, 3), dtype=np.float32)
