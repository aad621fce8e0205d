"""Quick start: learn a motion from arrays, learn from a failure, optimise a path.

Demonstrations go over or under a disk at (5, 0); their average runs through it. The
policy (PoE, the paper's method) is fitted to plain arrays, a path is drawn, a collision
check written here judges it, a failure is fed back, and the optimiser is run on the
learned density and on a density written by hand.

    .venv/bin/python examples/api_quickstart.py
"""

import numpy as np

from negfb_control import PoE
from planners import optimise_density

rng = np.random.default_rng(0)
t = np.linspace(0.0, 1.0, 80)
demos = []
for k in range(6):  # three over the disk, three under, each an array (n_steps, 2) uniform in phase
    side = 1.0 if k % 2 == 0 else -1.0
    x = np.column_stack([10 * t, side * 2.5 * np.sin(np.pi * t) + rng.normal(0, 0.05, len(t))])
    x[0], x[-1] = (0.0, 0.0), (10.0, 0.0)
    demos.append(x)


def collides(path: np.ndarray) -> bool:
    """The user's own check: does the path come within 1.2 of the disk's centre (5, 0)?"""
    return bool(np.min(np.linalg.norm(path - [5.0, 0.0], axis=1)) < 1.2)


policy = PoE(n_components=8, threshold=10.0, random_state=0).fit(demos)
print("mean log density of the demonstrations:", round(policy.score(demos), 3))

# one feedback cycle: the moment readout's mean runs between the behaviours, through the disk
average = np.mean(demos, axis=0)
print("the average path collides:", collides(average))
policy.add_failure(average)  # learn from that one failure
paths = policy.sample(n_samples=5, random_state=1)  # (5, n_steps, 2), at the phases policy.times_
n_colliding = sum(collides(p) for p in paths)
print("sampled paths that collide after one failure:", n_colliding, "of", len(paths))

# optimise a path through the learned density (start and goal fixed); the density is far
# narrower along the path than across it, so the limited-memory Hessian needs a few hundred steps
ends = {"start": [0.0, 0.0], "goal": [10.0, 0.0]}
result = optimise_density(policy, **ends, n_knots=50, random_state=2, max_iter=1000)
print("optimised on the policy:", result.status, "collides:", collides(result.x))


class Corridor:
    """A density of your own: a Gaussian tube around a curve over the disk."""

    def log_density(self, t: np.ndarray, x: np.ndarray) -> np.ndarray:
        centre = np.column_stack([10 * t, 3.0 * np.sin(np.pi * t)])
        return -0.5 * np.sum((x - centre) ** 2, axis=1) / 0.25

    def grad_log_density(self, t: np.ndarray, x: np.ndarray) -> np.ndarray:
        centre = np.column_stack([10 * t, 3.0 * np.sin(np.pi * t)])
        return -(x - centre) / 0.25


mine = optimise_density(Corridor(), start=[0.0, 0.0], goal=[10.0, 0.0], n_knots=50, random_state=0)
print(
    "optimised on my density:", mine.status, "height at the middle:", round(float(mine.x[25, 1]), 2)
)
