"""``check_backend``: does a backend keep the ``Backend`` contract? (gymnasium's
``env_checker`` in spirit: types, shapes, units, determinism under a seed.)

Run it on every backend, simulated or real (tests/test_sim.py and tests/test_pr2.py
do)::

    problems = check_backend(make_backend("sim", scenario), scenario)
    assert not problems, "\\n".join(problems)

It drives the robot a few millimetres from the start pose and back, and closes the
backend at the end. A real robot is not bit-for-bit repeatable: pass
``deterministic=False`` to skip the determinism checks: one seed gives one outcome, and
(as Gymnasium's checker asks) a different seed gives a different one, or the seed is
ignored.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from grc.backends import Backend
from grc.core.frame import Frame
from grc.core.frame import Calibration
from grc.core.geometry import wrap_angle


def check_backend(
    backend: Any,
    scenario: Any,
    *,
    seed: int = 0,
    step: float = 0.003,
    position_tol: float = 0.005,
    angle_tol: float = 0.05,
    deterministic: bool = True,
    seeded: bool = True,
) -> list[str]:
    """Check ``backend`` against the contract; an empty list means it keeps it.

    Parameters
    ----------
    backend : Backend
        The backend under test (it is reset, moved a little, and closed).
    scenario : Scenario
        Its scenario: the start pose, and the plane the camera must cover.
    seed : int
        The seed for ``reset``.
    step : float
        How far (m) the checker moves the robot from the start pose, along +x and back.
    position_tol, angle_tol : float
        How close (m, rad) a reached pose must be to its command.
    deterministic : bool
        Whether two resets with one seed must give identical frames and poses, and a
        reset with another seed (``seed + 1``) a different first frame or reached poses.
    seeded : bool
        Whether the backend has random sources the seed must change (with
        ``deterministic``); pass False for a noiseless one (no camera noise, no actuator
        error), whose outcome rightly ignores the seed.

    Returns
    -------
    list of str
        One message per problem found.
    """
    problems: list[str] = []
    if not isinstance(backend, Backend):
        names = ("name", "calibration", "reset", "capture", "move_to", "close")
        missing = [a for a in names if not hasattr(backend, a)]
        problems.append(f"does not implement the Backend protocol (missing: {', '.join(missing)})")
        return problems
    if not isinstance(backend.name, str) or not backend.name:
        problems.append(f"name must be a non-empty str, got {backend.name!r}")
    calibration = backend.calibration
    if not isinstance(calibration, Calibration):
        problems.append(f"calibration must be a grc.core.frame.Calibration, got {type(calibration).__name__}")
        calibration = None
    else:
        problems += _check_calibration(calibration, scenario)

    start = np.asarray(scenario.start, dtype=float)
    first = _call(problems, "reset(seed)", backend.reset, seed)
    if first is None:
        return problems
    problems += _check_frame(first, "reset(seed)", calibration)
    if not problems and not _close_pose(first.pose, start, position_tol, angle_tol):
        problems.append(
            f"reset(seed) frame pose {np.round(first.pose, 4).tolist()} is not the start pose {start.tolist()}"
        )
    frame = _call(problems, "capture()", backend.capture)
    if frame is not None:
        problems += _check_frame(frame, "capture()", calibration)
        if _is_number(frame.t) and _is_number(first.t) and frame.t < first.t:
            problems.append(f"capture() clock went backwards ({frame.t} < {first.t})")

    commands = [start + np.array([step, 0.0, 0.0]), start]
    run1 = _moves(problems, backend, commands, calibration, position_tol, angle_tol)

    if deterministic and run1 is not None:
        again = _call(problems, "a second reset(seed)", backend.reset, seed)
        if again is not None and isinstance(again.image, np.ndarray) and isinstance(first.image, np.ndarray):
            if again.image.shape != first.image.shape or not np.array_equal(again.image, first.image):
                problems.append("not deterministic: two reset(seed) calls with one seed gave different frames")
            if not np.array_equal(np.asarray(again.pose), np.asarray(first.pose)):
                problems.append("not deterministic: two reset(seed) calls with one seed gave different poses")
            _call([], "capture()", backend.capture)  # the same calls as the first episode
            run2 = _moves([], backend, commands, calibration, position_tol, angle_tol)
            if run2 is not None:
                if any(not np.array_equal(a, b) for a, b in zip(run1[0], run2[0])):
                    problems.append("not deterministic: one seed, same commands, different reached poses")
                if any(not np.array_equal(a, b) for a, b in zip(run1[1], run2[1])):
                    problems.append("not deterministic: one seed, same commands, different frames")
        other = _call(problems, "reset(another seed)", backend.reset, seed + 1) if seeded else None
        if other is not None and isinstance(other.image, np.ndarray) and isinstance(first.image, np.ndarray):
            run3 = _moves([], backend, commands, calibration, position_tol, angle_tol)
            same_frame = other.image.shape == first.image.shape and np.array_equal(other.image, first.image)
            same_moves = run3 is not None and all(
                np.array_equal(a, b) for a, b in zip(run1[0] + run1[1], run3[0] + run3[1])
            )
            if same_frame and same_moves:
                problems.append(
                    f"the seed is ignored: reset({seed}) and reset({seed + 1}) gave the same frames and reached poses"
                )

    for attempt in ("close()", "a second close()"):
        _call(problems, attempt, backend.close)
    return problems


def _check_calibration(calibration: Calibration, scenario: Any) -> list[str]:
    problems = []
    h = np.asarray(calibration.homography)
    if h.shape != (3, 3) or not np.all(np.isfinite(h)) or abs(np.linalg.det(h)) < 1e-12:
        return [f"calibration.homography must be a finite invertible 3x3 array, got {h!r}"]
    size = calibration.image_size
    if len(size) != 2 or not all(isinstance(v, (int, np.integer)) and v > 0 for v in size):
        return [f"calibration.image_size must be (width, height) positive ints, got {size!r}"]
    start = np.asarray(scenario.start, dtype=float)[:2]
    back = calibration.to_plane(calibration.to_pixels(start))
    if not np.allclose(back, start, atol=1e-9):
        problems.append("calibration.to_plane does not invert to_pixels")
    u, v = calibration.to_pixels(start)
    if not (0 <= u < size[0] and 0 <= v < size[1]):
        problems.append(f"the start pose maps to pixel ({u:.0f}, {v:.0f}), outside the {size[0]}x{size[1]} image")
    return problems


def _check_frame(frame: Any, label: str, calibration: Calibration | None) -> list[str]:
    if not isinstance(frame, Frame):
        return [f"{label} must return a grc.backends.Frame, got {type(frame).__name__}"]
    problems = []
    image = frame.image
    if not isinstance(image, np.ndarray):
        problems.append(f"{label}: Frame.image must be a numpy array, got {type(image).__name__}")
    else:
        if image.dtype != np.uint8:
            problems.append(f"{label}: Frame.image dtype must be uint8, got {image.dtype}")
        if image.ndim != 3 or image.shape[2] != 3:
            problems.append(f"{label}: Frame.image must be (h, w, 3) BGR, got shape {image.shape}")
        elif calibration is not None and (image.shape[1], image.shape[0]) != tuple(calibration.image_size):
            problems.append(
                f"{label}: image is {image.shape[1]}x{image.shape[0]} but calibration.image_size is "
                f"{calibration.image_size[0]}x{calibration.image_size[1]}"
            )
    problems += _check_pose(frame.pose, f"{label}: Frame.pose")
    if not _is_number(frame.t):
        problems.append(f"{label}: Frame.t must be a finite number of seconds, got {frame.t!r}")
    truth = frame.truth
    if not isinstance(truth, dict) or not all(isinstance(k, str) and _is_number(v) for k, v in truth.items()):
        problems.append(f"{label}: Frame.truth must map str to finite numbers, got {frame.truth!r}")
    return problems


def _check_pose(pose: Any, label: str) -> list[str]:
    if not isinstance(pose, np.ndarray):
        return [f"{label} must be a numpy array [x, y, theta], got {type(pose).__name__}"]
    if pose.shape != (3,) or not np.issubdtype(pose.dtype, np.floating):
        return [f"{label} must be a float array of shape (3,), got {pose.dtype} {pose.shape}"]
    if not np.all(np.isfinite(pose)):
        return [f"{label} must be finite, got {pose.tolist()}"]
    return []


def _moves(problems, backend, commands, calibration, position_tol, angle_tol):
    reached, frames = [], []
    for command in commands:
        label = f"move_to({np.round(command, 4).tolist()})"
        pose = _call(problems, label, backend.move_to, command.copy())
        if pose is None:
            return None
        found = _check_pose(pose, f"{label} result")
        problems += found
        if found:
            return None
        if not _close_pose(pose, command, position_tol, angle_tol):
            problems.append(
                f"{label} reached {np.round(pose, 4).tolist()}, further than {position_tol} m / {angle_tol} rad"
            )
        frame = _call(problems, "capture() after move_to", backend.capture)
        if frame is None:
            return None
        problems += _check_frame(frame, "capture() after move_to", calibration)
        shown = frame.pose
        if isinstance(shown, np.ndarray) and shown.shape == (3,) and not np.allclose(shown, pose, atol=1e-9):
            problems.append(f"capture() after {label} reports pose {shown.tolist()}, not the reached {pose.tolist()}")
        reached.append(np.array(pose))
        frames.append(frame.image.copy() if isinstance(frame.image, np.ndarray) else None)
    return reached, frames


def _call(problems: list[str], label: str, fn, *args):
    try:
        return fn(*args)
    except Exception as e:  # noqa: BLE001 - a checker reports every failure, it never raises
        problems.append(f"{label} raised {type(e).__name__}: {e}")
        return None


def _close_pose(a, b, position_tol: float, angle_tol: float) -> bool:
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return bool(np.hypot(*(a[:2] - b[:2])) <= position_tol and abs(float(wrap_angle(a[2] - b[2]))) <= angle_tol)


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool) and math.isfinite(float(v))
