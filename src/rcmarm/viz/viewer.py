"""``rcmarm view``: an interactive web viewer of an RCM arm (viser).

The viewer serves one shared scene: every browser tab sees the same arm, the same target and the
same controls, and closing a tab loses nothing. Two threads run beside viser's own:

* the control thread steps the resolved-rates controller (:class:`rcmarm.control.ResolvedRates`)
  at a fixed rate (by default ``1 / params.dt``: real time) while a target is being tracked;
* the scene thread pushes the link poses, the readouts and the replay clock to the browser at
  ``scene_rate`` (30 Hz), only when something changed.

>>> from rcmarm.viz.viewer import Viewer
>>> with Viewer(port=0) as v:                     # doctest: +SKIP
...     X = v.robot.pose(v.q, v.robot.arm.eef_frame)
...     X[:3, 3] += [0.01, 0.0, 0.0]
...     v.set_target(X)                           # the arm follows, live

Units: q in rad or m (as ``robot.q``), poses 4×4 in the base frame, errors in m and rad.
"""

from __future__ import annotations

import contextlib
import io
import math
import os
import threading
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..control import MODES, Controller, ResolvedRatesParams, StepResult, make_controller
from ..control.controller import validate_pose
from ..exceptions import ConfigurationError, ControlError, RcmarmError, RcmarmWarning
from ..exceptions import ViewerError as ViewerError  # its older import path
from ..hosts import is_loopback
from ..kinematics.se3 import pose_error
from ..robot import Robot
from ..sim.loop import ArmLoop, ReachRule
from ..sim.plant import KinematicPlant
from .arm3d import (
    add_link_meshes,
    add_stage,
    arm_geometry,
    camera_pose,
    geometry_points,
    gizmo_scale,
    instrument_box,
    set_link_poses,
)
from .arm3d import node_name as _node
from .arm3d import wxyz as _wxyz
from .playback import Playback, browser_float
from .server import _check_host, quiet_connection_errors, serve_until_closed
from .server import start_server as start_server
from .server import stop_server as stop_server

if TYPE_CHECKING:  # pragma: no cover
    import viser

__all__ = ["Viewer", "Readout", "is_loopback",
           "NEAR_LIMIT_FRACTION", "LABEL_GAP", "label_positions", "browser_float",
           "quiet_connection_errors"]

#: A joint within this fraction of its range from a limit is flagged "near a limit".
NEAR_LIMIT_FRACTION = 0.05

_FIG1 = (("base", "base"), ("car", "p_car"), ("rcm", "RCM"), ("eef", "end effector"))
_TARGET_COLOR = (230, 120, 20)
_PATH_COLOR = (220, 0, 170)


@dataclass(frozen=True)
class Readout:
    """What the viewer's readout panel shows.

    Attributes:
        position_error: [m] of the driven frame from the target (nan without a target).
        orientation_error: [rad], likewise.
        sigma_min: smallest singular value of the mode's task Jacobian at q (nan without an arm).
        rcm_drift: [m] distance of the RCM point from where it was when the user last placed
            the arm (slider, Home, mode change); in a replay, from the run's first sample.
        near_limits: names of the joints within ``NEAR_LIMIT_FRACTION`` of a limit.
        status: ``idle``, ``refused``, the last controller step's status while a reach runs
            (``moving``, ``limited``, ``stalled``...), the done rule's once it is over
            (``converged``, ``stalled``, ``singular``, ``no_progress``: the rule of every arm
            loop, :class:`rcmarm.sim.loop.ReachRule`); ``replay`` in a replay.
        message: a line for the user (e.g. why a target was refused), or "".
    """

    position_error: float
    orientation_error: float
    sigma_min: float
    rcm_drift: float
    near_limits: tuple[str, ...]
    status: str
    message: str = ""


# ------------------------------------------------------------------------------ helpers
def _pose_from_wxyz(wxyz: ArrayLike, position: ArrayLike) -> NDArray[np.float64]:
    w, x, y, z = np.asarray(wxyz, dtype=float)
    X = np.eye(4)
    from scipy.spatial.transform import Rotation  # lazy: keeps `rcmarm` start-up quick
    X[:3, :3] = Rotation.from_quat([x, y, z, w]).as_matrix()
    X[:3, 3] = np.asarray(position, dtype=float)
    return X


def _load_model(model: Robot | str | os.PathLike | None) -> Robot:
    if isinstance(model, Robot):
        return model
    from ..model.loader import _is_name
    from ..robot import load_robot

    if model is not None and not _is_name(model):  # a bundled model's name is no file
        p = Path(model)
        if not p.is_file():
            what = "is a folder, not a model file" if p.is_dir() else "not found"
            raise ViewerError(f"model file {what}: {p} (give a .urdf, an arm .toml or a "
                              "bundled model's name)")
    with warnings.catch_warnings():
        # A model without its meshes still has its kinematics; the viewer draws it with
        # capsules and says so once (_build_scene), instead of the loader's warning.
        warnings.filterwarnings("ignore", message=r".*mesh file\(s\) not found",
                                category=RcmarmWarning)
        return load_robot(model)


# ------------------------------------------------------------------------------ the viewer
class Viewer:
    """An interactive web viewer of an RCM arm: meshes, frames, joint sliders, a target gizmo.

    Args:
        robot: a :class:`Robot`, a path to a URDF or an arm TOML, or None for the bundled arm.
        host: address to bind (default loopback; anything else warns: the page has no login).
        port: TCP port; 0 picks a free one (see :attr:`port`).
        mode: control mode of the target gizmo (``spherical``, ``cartesian5``, ``cartesian6``,
            ``full``); ignored for a replay, which shows the run's mode.
        run: a ``rcmarm simulate`` output folder to replay instead of live control.
        params: controller parameters (default :class:`ResolvedRatesParams`).
        control_rate: controller steps per second [Hz] (default ``1 / params.dt``: real time).
        scene_rate: scene updates per second [Hz].
        verbose: let viser print its banner and connection messages.
        controller: any :class:`~rcmarm.control.Controller` to drive the target with (e.g. a
            ``TaskPriority`` with a custom stack) instead of the mode's default; its ``params``
            are used. Choosing a mode in the page replaces it with that mode's default.

    Raises:
        ViewerError: the port is in use, the run does not fit the model.
        MissingDependencyError: viser is not installed (``pip install 'rcmarm[viz]'``).
        RcmarmError: the model or the run folder is malformed (load_robot / load_run), or the
            mode is unknown (:class:`ControlError`).
    """

    #: A reach whose error has not fallen for this long [s] is over (stalled, singular,
    #: no_progress): the done rule's window (:class:`rcmarm.sim.loop.ReachRule`).
    stall_window: float = 0.5

    def __init__(self, robot: Robot | str | os.PathLike | None = None, host: str = "127.0.0.1",
                 port: int = 8080, mode: str = "spherical", *,
                 run: str | os.PathLike | None = None,
                 params: ResolvedRatesParams | None = None,
                 control_rate: float | None = None, scene_rate: float = 30.0,
                 verbose: bool = False, controller: Controller | None = None):
        # Everything that can fail on user input is checked before the server starts.
        self.robot: Robot = _load_model(robot)
        self.params = params or ResolvedRatesParams()
        self._replay: _Replay | None = _Replay.load(run, self.robot) if run is not None else None
        if self._replay is not None and self._replay.mode in MODES:
            mode = self._replay.mode
        if mode not in MODES:
            raise ControlError(f"unknown control mode {mode!r}; valid: {', '.join(MODES)}")
        self._has_arm = self.robot.arm is not None
        if controller is not None:  # any Controller; the mode dropdown can replace it
            if not isinstance(controller, Controller):
                raise ControlError(f"controller must be a rcmarm Controller, got {controller!r}")
            if not self._has_arm:
                raise ControlError("a controller needs a model with an arm description")
            self.params = controller.params
        self._ctrl: Controller | None = controller
        if controller is None and self._has_arm:
            self._ctrl = make_controller(mode, self.params, robot=self.robot)
        rate = control_rate if control_rate is not None else 1.0 / self.params.dt
        for name, r in (("control_rate", rate), ("scene_rate", scene_rate)):
            if not (isinstance(r, (int, float)) and math.isfinite(r) and r > 0):
                raise ViewerError(f"{name} must be a positive number of Hz, got {r!r}")
        self.control_rate, self.scene_rate = float(rate), float(scene_rate)
        _check_host(host, port)

        # ---- state (guarded by _lock)
        self._lock = threading.RLock()
        self._push_lock = threading.Lock()  # one scene push at a time, in q order
        self._tls = threading.local()
        self._q = self.robot.home
        self._version = 0  # bumped whenever q changes
        self._slider_version = 0  # q version the sliders show
        self._target: NDArray[np.float64] | None = None
        self._tracking = False
        self._last_step: StepResult | None = None
        # the arm loop of live control (its kinematic plant moves q), started where q was
        # set; the done rule; the reach (target) it judges
        self._armloop: ArmLoop | None = None
        self._rule: ReachRule | None = None
        self._reach = 0  # bumped for each new target
        self._rule_reach = -1
        self._status = "idle"
        self._message = ""
        self._rcm_anchor = self._rcm_point(self._q)
        self._stop = threading.Event()
        self._wake = threading.Event()
        self._closed = False
        self._gizmo_hook: Callable[[NDArray[np.float64]], None] | None = None

        # ---- server and scene
        self._verbose = verbose
        self._server: viser.ViserServer = start_server(host, port, f"rcmarm · {self.robot.name}",
                                                       verbose)
        try:
            self.host = host
            self.port = int(self._server.get_port())
            self._build_scene()
            self._build_gui()
            self._draw_fixtures()
            if self._replay is not None:
                self._build_replay()
            elif self._has_arm:
                self._place_target_at_current()
            self._push_scene(force=True)
        except BaseException:
            with self._quiet():
                self._server.stop()
            raise
        self._threads = [threading.Thread(target=self._scene_loop, name="rcmarm-view-scene",
                                          daemon=True)]
        if self._replay is None and self._has_arm:
            self._threads.append(threading.Thread(target=self._control_loop,
                                                  name="rcmarm-view-control", daemon=True))
        for t in self._threads:
            t.start()

    # ------------------------------------------------------------------ public API
    @property
    def url(self) -> str:
        """The page's address, e.g. ``http://127.0.0.1:8080``."""
        host = "localhost" if self.host in ("0.0.0.0", "::") else self.host
        if ":" in host:
            host = f"[{host}]"
        return f"http://{host}:{self.port}"

    @property
    def server(self) -> viser.ViserServer:
        """The underlying :class:`viser.ViserServer` (scene and GUI handles)."""
        return self._server

    @property
    def q(self) -> NDArray[np.float64]:
        """Current actuated joint values (n,) [rad, m] (a copy)."""
        with self._lock:
            return self._q.copy()

    @property
    def target(self) -> NDArray[np.float64] | None:
        """The target pose (4, 4) of the driven frame, or None (a copy)."""
        with self._lock:
            return None if self._target is None else self._target.copy()

    @property
    def tracking(self) -> bool:
        """True while the controller is moving the arm toward the target."""
        with self._lock:
            return self._tracking

    @property
    def mode(self) -> str:
        """Name of the control mode."""
        return self._ctrl.name if self._ctrl is not None else ""

    @property
    def driven_frame(self) -> int | None:
        """Index (in ``robot.frame_names``) of the frame the target drives, None without arm."""
        return self._ctrl.frame(self.robot) if self._ctrl is not None else None

    @property
    def last_step(self) -> StepResult | None:
        """The controller's last step (None before the first)."""
        with self._lock:
            return self._last_step

    @property
    def closed(self) -> bool:
        return self._closed

    def set_q(self, q: ArrayLike) -> None:
        """Put the arm at ``q``: stops tracking and places the target at the new pose. ``q``
        (n,) all actuated joints, or the arm's joints without the gripper (what
        :meth:`rcmarm.Arm.measured_jp` returns, e.g. a PSM's six; the gripper keeps its value).

        Raises:
            ConfigurationError: wrong shape, NaN, or a value outside the joint limits.
        """
        arm = self.robot.arm
        try:
            qv: NDArray[np.float64] | None = np.asarray(q, dtype=float)
        except (TypeError, ValueError):
            qv = None  # check_q names the problem
        if (qv is not None and arm is not None and arm.gripper
                and qv.shape == (self.robot.n - len(arm.gripper),)):
            full = self.q
            full[[i for i in range(self.robot.n) if i not in arm.gripper]] = qv
            q = full
        qa = self.robot.check_q(q)
        r = self.robot
        bad = [f"{n} = {v:g} (limits {lo:g} .. {hi:g})" for n, v, lo, hi in
               zip(r.actuated_joint_names, qa, r.lower, r.upper, strict=True)
               if not lo - 1e-9 <= v <= hi + 1e-9]
        if bad:
            raise ConfigurationError(f"q outside the joint limits: {'; '.join(bad)}")
        self._user_q(np.clip(qa, self.robot.lower, self.robot.upper), sync_sliders=True)

    def focus(self, what: str = "instrument"
              ) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        """Point the camera (of every connected browser, and of those that connect later) at
        the instrument and the incision at the current joints (``"instrument"``), or at the
        whole arm (``"arm"``). Returns (look_at, position) [m, base frame]."""
        if what not in ("instrument", "arm"):
            raise RcmarmError(f"unknown focus {what!r}; valid: instrument, arm")
        with self._lock:
            q = self._q.copy()
        box = instrument_box(self.robot, q) if what == "instrument" else None
        look, pos = (camera_pose(*box, min_size=0.08) if box is not None
                     else camera_pose(*self._extent))
        cam = self._server.initial_camera
        cam.look_at, cam.position = look, pos
        for client in self._server.get_clients().values():
            with client.atomic():
                # position first, then look_at (each keeps the other): look_at first left a
                # connected browser looking at a point between the old and the new view
                client.camera.position = pos
                client.camera.look_at = look
                client.camera.up_direction = (0.0, 0.0, 1.0)
        return look, pos

    def go_home(self) -> None:
        """Put the arm at ``robot.home`` (the Home button)."""
        self._user_q(self.robot.home, sync_sliders=True)

    def set_target(self, X: ArrayLike) -> None:
        """Drive the mode's frame to the pose ``X`` (4, 4), as a drag of the gizmo does (with
        teleoperation attached: move the master there).

        Raises:
            ControlError: not a rigid transform, NaN, too close to the RCM point; or the robot
                has no arm description, or the viewer replays a run.
        """
        if self._ctrl is None or self._replay is not None:
            raise ControlError("this viewer has no live control (no arm description, or a "
                               "replay)")
        with self._lock:
            q = self._q.copy()
        if self._gizmo_hook is not None:  # the gizmo is a teleoperation master: a master pose
            Xa = validate_pose(X)
            self._gizmo_hook(Xa)
        else:
            Xa = self._ctrl.check_target(self.robot, q, X)
            self._apply_target(Xa.copy())
        wxyz = _wxyz(Xa[:3, :3])
        assert self._gizmo is not None  # live control has a target gizmo
        self._gizmo.wxyz, self._gizmo.position = wxyz, Xa[:3, 3]
        self._place_target_label(Xa[:3, 3])

    def set_mode(self, mode: str) -> None:
        """Switch the control mode; the target moves to the new driven frame's pose."""
        if mode not in MODES:
            raise ControlError(f"unknown control mode {mode!r}; valid: {', '.join(MODES)}")
        if self._replay is not None or not self._has_arm:
            raise ControlError("this viewer has no live control (no arm description, or a "
                               "replay)")
        with self._lock:
            if self._ctrl is not None and mode == self._ctrl.name:
                return
            self._ctrl = make_controller(mode, self.params, robot=self.robot)
            self._ctrl.reset(self.robot, self._q)
            self._draw_fixtures()
            self._tracking = False
            self._rcm_anchor = self._rcm_point(self._q)
        self._tls.syncing = True
        try:
            self.mode_dropdown.value = mode  # type: ignore[misc]  # viser's setter
        finally:
            self._tls.syncing = False
        self._place_target_at_current()

    def show_link_frames(self, show: bool = True) -> None:
        """Show or hide the axes of every link frame (the "link frames" checkbox)."""
        self.link_frames_checkbox.value = bool(show)  # type: ignore[misc]  # viser's setter

    def show_meshes(self, show: bool = True) -> None:
        """Show or hide the link meshes (the "meshes" checkbox)."""
        self.meshes_checkbox.value = bool(show)  # type: ignore[misc]  # viser's setter

    def readout(self) -> Readout:
        """The values of the readout panel, computed now."""
        with self._lock:
            q = self._q.copy()
            X_ref = None if self._target is None else self._target.copy()
            status, message, ctrl = self._status, self._message, self._ctrl
        near = self._near_limits(q)
        if self._replay is not None:
            return self._replay.readout(q, near)
        pe = oe = sig = drift = math.nan
        if ctrl is not None:
            X = self.robot.fk(q)
            # the errors of the driven frame (eq. 16); sigma_min of the controller's last step
            last = self.last_step
            sig = last.sigma_min if last is not None else math.nan
            if X_ref is not None:
                e = pose_error(X_ref, X[ctrl.frame(self.robot)])
                pe, oe = float(np.linalg.norm(e[:3])), float(np.linalg.norm(e[3:]))
            assert self.robot.arm is not None  # a controller implies an arm
            drift = float(np.linalg.norm(X[self.robot.arm.rcm_frame, :3, 3] - self._rcm_anchor))
        return Readout(pe, oe, sig, drift, near, status, message)

    def wait_idle(self, timeout: float = 10.0) -> bool:
        """Wait until the reach is done (the done rule: converged, stalled, singular,
        no_progress); True if it is."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if not self.tracking:
                return True
            time.sleep(0.01)
        return not self.tracking

    def refresh(self) -> None:
        """Push the current state to the scene now (the scene thread does it at scene_rate)."""
        self._push_scene(force=True)

    # replay
    @property
    def replay_time(self) -> float | None:
        """Time [s] shown in a replay, None without one."""
        return None if self._replay is None else self._replay.t[self._replay.k]

    def set_replay_time(self, t: float) -> None:
        """Show the replay at time ``t`` [s] (clamped to the run)."""
        if self._replay is None:
            raise ViewerError("no run to replay (start the viewer with run=...)")
        t = float(np.clip(t, 0.0, self._replay.t[-1]))
        self.time_slider.value = t  # type: ignore[misc]  # viser's setter

    def play(self, playing: bool = True) -> None:
        """Start (or with False pause) the replay."""
        if self._replay is None:
            raise ViewerError("no run to replay (start the viewer with run=...)")
        if playing != self._replay.playing:
            self.play_button.value = True  # type: ignore[misc]  # a click toggles

    @property
    def playing(self) -> bool:
        return self._replay is not None and self._replay.playing

    def serve_forever(self) -> None:
        """Block until :meth:`close` is called (from another thread) or Ctrl-C."""
        serve_until_closed(self._stop, self.close)

    def close(self) -> None:
        """Stop the threads and the server (idempotent)."""
        if self._closed:
            return
        self._closed = True
        self._stop.set()
        self._wake.set()
        for t in self._threads:
            if t is not threading.current_thread():
                t.join(timeout=5.0)
        stop_server(self._server, self._verbose)

    def __enter__(self) -> Viewer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        state = "closed" if self._closed else self.url
        kind = "replay" if self._replay is not None else f"mode={self.mode!r}"
        return f"Viewer({self.robot.name!r}, {state}, {kind})"

    def _quiet(self) -> contextlib.AbstractContextManager[Any]:
        """Swallow viser's start/stop banners on stdout unless ``verbose`` (a library does
        not print; the CLI prints the URL itself)."""
        if self._verbose:
            return contextlib.nullcontext()
        return contextlib.redirect_stdout(io.StringIO())

    # ------------------------------------------------------------------ state changes
    def _rcm_point(self, q: NDArray[np.float64]) -> NDArray[np.float64]:
        if self.robot.arm is None:
            return np.zeros(3)
        return self.robot.pose(q, self.robot.arm.rcm_frame)[:3, 3].copy()

    def _user_q(self, q: NDArray[np.float64], sync_sliders: bool) -> None:
        """q set by the user (slider, Home, API): stop tracking, re-anchor, move the target."""
        with self._lock:
            self._q = np.array(q, dtype=float)
            self._version += 1
            if not sync_sliders:
                self._slider_version = self._version
            self._tracking = False
            self._status, self._message = "idle", ""
            self._rcm_anchor = self._rcm_point(self._q)
            if self._ctrl is not None:  # a new run here: the incision point is this q's RCM
                self._ctrl.reset(self.robot, self._q)
        if self._replay is None and self._has_arm:
            self._place_target_at_current()

    def _place_target_at_current(self) -> None:
        """Put the target (and the gizmo) on the driven frame's current pose: the arm holds."""
        assert self._ctrl is not None and self._gizmo is not None  # live control
        with self._lock:
            X = self.robot.pose(self._q, self._ctrl.frame(self.robot))
            self._target = X.copy()
            self._tracking = False
        self._gizmo.wxyz, self._gizmo.position = _wxyz(X[:3, :3]), X[:3, 3]
        self._place_target_label(X[:3, 3])

    def _apply_target(self, X: NDArray[np.float64]) -> None:
        with self._lock:
            self._target = X
            self._reach += 1
            self._tracking = True
            self._status, self._message = "moving", ""
        self._wake.set()

    def _place_target_label(self, p: ArrayLike) -> None:
        label = getattr(self, "target_label", None)
        if label is not None:
            label.position = np.asarray(p, dtype=float) - [0.0, 0.0, LABEL_GAP]

    def _on_gizmo(self, event: Any) -> None:
        h = event.target
        X = _pose_from_wxyz(h.wxyz, h.position)
        if np.all(np.isfinite(X)):
            self._place_target_label(X[:3, 3])
        if self._gizmo_hook is not None:  # the gizmo is a teleoperation master
            self._gizmo_hook(X)
            return
        try:
            with self._lock:
                q = self._q.copy()
            assert self._ctrl is not None  # the gizmo exists with live control only
            X = self._ctrl.check_target(self.robot, q, X)
        except ControlError as e:
            with self._lock:
                self._tracking = False
                self._status, self._message = "refused", str(e)
            return
        self._apply_target(X)

    def _near_limits(self, q: NDArray[np.float64]) -> tuple[str, ...]:
        lo, hi = self.robot.lower, self.robot.upper
        out = []
        for i, name in enumerate(self.robot.actuated_joint_names):
            if not (math.isfinite(lo[i]) and math.isfinite(hi[i])) or hi[i] <= lo[i]:
                continue
            m = NEAR_LIMIT_FRACTION * (hi[i] - lo[i])
            if q[i] - lo[i] < m or hi[i] - q[i] < m:
                out.append(name)
        return tuple(out)

    # ------------------------------------------------------------------ threads
    def _control_loop(self) -> None:
        """Controller steps at ``control_rate`` while tracking; sleeps otherwise."""
        tick = 0.005  # [s] steps are run in batches of tick · control_rate
        batch = max(1, round(self.control_rate * tick))
        period = batch / self.control_rate
        next_t = time.perf_counter()
        while not self._stop.is_set():
            if not self.tracking:
                self._wake.wait(0.1)
                self._wake.clear()
                next_t = time.perf_counter()
                continue
            for _ in range(batch):
                with self._lock:
                    if not self._tracking or self._target is None:
                        break
                    try:
                        self._control_period()
                    except RcmarmError as e:  # pragma: no cover - defensive
                        self._tracking = False
                        self._status, self._message = "refused", str(e)
                        break
            next_t += period
            delay = next_t - time.perf_counter()
            if delay > 0:
                self._stop.wait(delay)
            elif delay < -0.1:  # fell behind (slow machine): drop the debt, keep the step size
                next_t = time.perf_counter()

    def _control_period(self) -> None:
        """One period of the arm loop toward the target (under ``_lock``): the kinematic plant
        moves q (:class:`rcmarm.sim.loop.ArmLoop`); the done rule of every arm loop
        (:class:`~rcmarm.sim.loop.ReachRule`) ends the reach."""
        ctrl = self._ctrl
        assert ctrl is not None and self._target is not None  # tracking needs live control
        lp = self._armloop
        if lp is None or lp.controller is not ctrl or self._q is not lp.q:
            # q placed by the user (or a new controller): the plant starts there
            lp = self._armloop = ArmLoop(self.robot, ctrl, KinematicPlant(), state=False)
            lp.start(self._q, reset=False)  # (the controller was reset where q was set)
            self._rule = ReachRule(ctrl.params, ctrl.controls(self.robot), self.stall_window)
        rule = self._rule
        assert rule is not None
        if self._reach != self._rule_reach:  # a new target: a new reach
            self._rule_reach = self._reach
            rule.begin(lp.k)
        step = lp.control(self._target)
        lp.apply(step)
        self._last_step = step
        self._status = step.status
        if not np.array_equal(lp.q, self._q):
            self._version += 1
        self._q = lp.q  # the plant's (the loop keeps q while the user does not set it)
        verdict = rule.check(lp.k, step)
        if verdict is not None:
            self._tracking = False
            self._status = verdict
            if verdict != "converged":
                self._message = rule.reason

    def _scene_loop(self) -> None:
        period = 1.0 / self.scene_rate
        last_readout = 0.0
        while not self._stop.wait(period):
            try:
                if self._replay is not None:
                    self._advance_replay()
                self._push_scene()
                now = time.monotonic()
                if now - last_readout >= 0.1:
                    last_readout = now
                    self._push_readout()
            except Exception as e:  # keep serving: one failed update is not the end
                if self._stop.is_set():
                    return
                self._warn_once(f"scene update failed ({type(e).__name__}: {e}); still "
                                "serving")

    def _warn_once(self, message: str) -> None:
        seen = self.__dict__.setdefault("_warned", set())
        if message not in seen:
            seen.add(message)
            warnings.warn(message, RcmarmWarning, stacklevel=2)

    # ------------------------------------------------------------------ scene
    def _build_scene(self) -> None:
        s = self._server
        robot = self.robot
        geometry = arm_geometry(robot)
        self.stick_frames: tuple[int, ...] = geometry.stick_frames
        if geometry.missing:
            self._warn_once(geometry.missing)
        # Camera and floor from the arm's extent at home.
        allp = geometry_points(geometry, robot.fk(self._q))
        lo, hi = allp.min(axis=0), allp.max(axis=0)
        self._extent = (lo, hi)
        # The camera frames the instrument and the incision (the whole 1.3 m arm left a 6 mm
        # fixture and the RCM a few pixels); "Whole arm" in the panel frames everything.
        focus = instrument_box(robot, self._q)
        self._focus_box = focus
        add_stage(s, lo, hi, focus=focus)
        self.gizmo_scale = gizmo_scale(*(focus or (lo, hi)))
        self.link_meshes: dict[int, Any] = add_link_meshes(s.scene, robot, geometry, "/robot")
        self.link_frames: dict[int, Any] = {
            f: s.scene.add_frame(f"/link_frames/{_node(n)}", axes_length=0.05,
                                 axes_radius=0.002, origin_radius=0.004, visible=False)
            for f, n in enumerate(robot.frame_names)}
        self._link_frames_label = {
            f: s.scene.add_label(f"/link_frames/{_node(n)}/label", n, visible=False,
                                 font_screen_scale=0.6)
            for f, n in enumerate(robot.frame_names)}

        arm = robot.arm
        fig1 = {"base": 0}
        if arm is not None:
            fig1.update(car=arm.car_frame, rcm=arm.rcm_frame, eef=arm.eef_frame)
        self._fig1_index = fig1
        self.fig1_frames: dict[str, Any] = {}
        self.fig1_labels: dict[str, Any] = {}
        for key, text in _FIG1:
            if key not in fig1:
                continue
            h = s.scene.add_frame(f"/fig1/{key}", axes_length=0.09, axes_radius=0.004)
            # In world space, not the frame's: labels of frames at one point (the PSM's base,
            # p_car and RCM) are stacked apart (_label_positions) instead of overprinted.
            self.fig1_labels[key] = s.scene.add_label(f"/fig1_label/{key}", text,
                                                      anchor="bottom-left")
            self.fig1_frames[key] = h
        self.rcm_sphere = None
        self.instrument_axis = None
        if arm is not None:
            # Sized to the instrument's view (12 mm at most): it marks the point, it does
            # not hide what is near it.
            r = float(np.clip(0.04 * self.gizmo_scale, 0.002, 0.012))
            self.rcm_sphere = s.scene.add_icosphere("/rcm_point", radius=r,
                                                    color=(220, 30, 30), cast_shadow=False)
            self.instrument_axis = s.scene.add_frame("/instrument_axis", show_axes=False)
            L = 0.35
            s.scene.add_line_segments(
                "/instrument_axis/line", np.array([[[0.0, 0.0, -L], [0.0, 0.0, L]]]),
                (220, 30, 30), thickness=3.0, thickness_units="screen")
            self._ins_frame = arm.insertion_frame

    def _push_scene(self, force: bool = False) -> None:
        with self._push_lock:
            self._push_scene_locked(force)

    def _push_scene_locked(self, force: bool) -> None:
        with self._lock:
            q, v = self._q.copy(), self._version
            slider_stale = self._slider_version != v
        if not force and v == getattr(self, "_pushed_version", -1):
            return
        robot = self.robot
        X = robot.fk(q)
        Q = _wxyz(X[:, :3, :3])
        P = X[:, :3, 3]
        with self._server.atomic():
            set_link_poses(self.link_meshes, X)
            if self.link_frames_checkbox.value:
                for f, h in self.link_frames.items():
                    h.wxyz, h.position = Q[f], P[f]
            for key, h in self.fig1_frames.items():
                f = self._fig1_index[key]
                h.wxyz, h.position = Q[f], P[f]
            for key, p in label_positions(
                    {k: P[self._fig1_index[k]] for k in self.fig1_frames}).items():
                self.fig1_labels[key].position = p
            if robot.arm is not None:
                # made with the arm
                assert self.rcm_sphere is not None and self.instrument_axis is not None
                p_rcm = P[robot.arm.rcm_frame]
                self.rcm_sphere.position = p_rcm
                z = X[self._ins_frame, :3, :3] @ robot.arm.insertion_axis
                # Any rotation taking local z to the insertion axis: the line is symmetric.
                from scipy.spatial.transform import Rotation  # lazy: keeps `rcmarm` start-up quick
                R = Rotation.align_vectors([z], [[0.0, 0.0, 1.0]])[0].as_matrix()
                self.instrument_axis.wxyz, self.instrument_axis.position = _wxyz(R), p_rcm
            if self._replay is not None:
                k = self._replay.k
                self._replay_target.wxyz = _wxyz(self._replay.target[k, :3, :3])
                self._replay_target.position = self._replay.target[k, :3, 3]
        if slider_stale or force:
            self._tls.syncing = True
            try:
                for i, sl in enumerate(self.joint_sliders):
                    shown = browser_float(sl.value)
                    if shown is None or abs(shown - q[i]) > 1e-9:
                        sl.value = float(q[i])
            finally:
                self._tls.syncing = False
            with self._lock:
                if self._version == v:
                    self._slider_version = v
        self._pushed_version = v

    # ------------------------------------------------------------------ GUI
    def _build_gui(self) -> None:
        g = self._server.gui
        robot = self.robot
        live = self._replay is None and self._has_arm
        with g.add_folder("Control", order=1.0):
            self.mode_dropdown = g.add_dropdown(
                "Mode", tuple(MODES), initial_value=self.mode or "spherical",
                disabled=not live, hint="resolved-rates mode of the target gizmo")
            self.home_button = g.add_button("Home", disabled=self._replay is not None,
                                            hint="put the arm at its home configuration")
            self.focus_button = g.add_button(
                "Focus on instrument", disabled=not self._has_arm,
                hint="frame the instrument and the incision at the current joints")
            self.whole_arm_button = g.add_button("Whole arm", hint="frame the whole arm")
            self.link_frames_checkbox = g.add_checkbox("Link frames", False,
                                                       hint="axes of every link frame")
            self.meshes_checkbox = g.add_checkbox("Meshes", True)
        with g.add_folder("Readout", order=2.0):
            self.readout_markdown = g.add_markdown("")
        self.joint_sliders: list[Any] = []
        with g.add_folder("Joints", order=3.0):
            for i, name in enumerate(robot.actuated_joint_names):
                prismatic = robot.joint_types[i] == "prismatic"
                lo, hi = float(robot.lower[i]), float(robot.upper[i])
                span = 0.5 if prismatic else math.pi
                lo = lo if math.isfinite(lo) else -span
                hi = hi if math.isfinite(hi) else span
                step = 1e-4 if prismatic else 1e-3
                sl = g.add_slider(f"{name} [{'m' if prismatic else 'rad'}]", lo, hi, step,
                                  float(np.clip(self._q[i], lo, hi)),
                                  disabled=self._replay is not None,
                                  hint=f"limits {lo:g} .. {hi:g} {'m' if prismatic else 'rad'}")
                sl.on_update(self._slider_callback(i))
                self.joint_sliders.append(sl)
        self._slider_labels = [sl.label for sl in self.joint_sliders]
        self._near_shown: tuple[str, ...] = ()

        @self.home_button.on_click
        def _(_event: Any) -> None:
            if self._replay is None:
                self.go_home()

        @self.focus_button.on_click
        def _(_event: Any) -> None:
            self.focus("instrument")

        @self.whole_arm_button.on_click
        def _(_event: Any) -> None:
            self.focus("arm")

        @self.mode_dropdown.on_update
        def _(_event: Any) -> None:
            if not getattr(self._tls, "syncing", False) and live:
                m = self.mode_dropdown.value
                if isinstance(m, str) and m in MODES:
                    self.set_mode(m)
                else:  # not one of the choices (a hostile client): show the mode in force
                    self._tls.syncing = True
                    try:
                        self.mode_dropdown.value = self.mode or "spherical"  # type: ignore[misc]
                    finally:
                        self._tls.syncing = False

        @self.link_frames_checkbox.on_update
        def _(_event: Any) -> None:
            show = bool(self.link_frames_checkbox.value)
            for f in self.link_frames:
                self.link_frames[f].visible = show
                self._link_frames_label[f].visible = show
            self._push_scene(force=True)

        @self.meshes_checkbox.on_update
        def _(_event: Any) -> None:
            for h in self.link_meshes.values():
                h.visible = bool(self.meshes_checkbox.value)

        self._gizmo = None
        if live:
            self._gizmo = self._server.scene.add_transform_controls(
                "/target", scale=self.gizmo_scale, line_width=3.0, depth_test=False)
            # World space, below the target (the end effector's label sits above its frame).
            self.target_label = self._server.scene.add_label("/target_label", "target",
                                                             anchor="top-right")

            async def on_gizmo(event: Any) -> None:
                # async: run on viser's event loop, in the order the drag events arrive
                self._on_gizmo(event)

            self._gizmo.on_update(on_gizmo)

    def attach_teleop(self, arm: Any, scale: float = 0.2) -> Any:
        """Make the target gizmo the master of a teleoperated ``arm`` (an :class:`rcmarm.Arm`
        of this viewer's model; started if it is not): a Teleop panel (scale, clutch) and the
        arm's measured configuration shown. Returns the :class:`~rcmarm.teleop.Teleop`."""
        from .teleop_panel import TeleopPanel

        return TeleopPanel(self, arm, scale).teleop

    def follow(self, arm: Any, rate: float = 30.0) -> Any:
        """Show a live arm: its measured joints at ``rate`` [Hz] until the returned
        :class:`~rcmarm.viz.follow.Follower` is stopped or the viewer closes. ``arm``: an
        :class:`rcmarm.Arm` in this process or a served one (:func:`rcmarm.connect`) of this
        viewer's model (joints matched by name, the jaw's too).

        Raises:
            rcmarm.exceptions.ViewerError: a joint the model does not have, a bad rate, a bad
                first sample.
        """
        from .follow import Follower

        return Follower(self, arm, rate)

    def _say(self, status: str, message: str) -> None:
        """Show a status and a message in the panel (from another thread)."""
        with self._lock:
            self._status, self._message = status, message
            self._version += 1

    def _show_measured(self, q: NDArray[np.float64]) -> None:
        """Show ``q`` (n,) measured elsewhere (a teleoperated arm): no tracking, no reset."""
        with self._lock:
            if not np.array_equal(q, self._q):
                self._q = np.array(q, dtype=float)
                self._version += 1

    @property
    def target_controls(self) -> Any:
        """The target gizmo (viser transform controls), None without live control."""
        return self._gizmo

    def _set_gui_value(self, handle: Any, value: float) -> None:
        """Show ``value`` in a GUI element without running its callback."""
        self._tls.syncing = True
        try:
            handle.value = float(value)
        finally:
            self._tls.syncing = False

    def _slider_callback(self, i: int) -> Callable[[Any], None]:
        def cb(_event: Any) -> None:
            # Every value from the browser is checked: a number, finite, within the limits
            # (a typed value beyond a limit is clamped, and the box shows the clamped value;
            # NaN or text is refused, and the box shows the joint's value again).
            if getattr(self._tls, "syncing", False) or self._replay is not None:
                return
            sl = self.joint_sliders[i]
            with self._lock:
                q = self._q.copy()
            v = browser_float(sl.value)
            name = self.robot.actuated_joint_names[i]
            if v is None:
                with self._lock:
                    self._status = "refused"
                    self._message = f"{name}: not a finite number ({sl.value!r}); kept {q[i]:g}"
                self._set_gui_value(sl, q[i])
                return
            c = float(np.clip(v, self.robot.lower[i], self.robot.upper[i]))
            q[i] = c
            self._user_q(q, sync_sliders=False)
            if c != v:
                self._set_gui_value(sl, c)
        return cb

    def _draw_fixtures(self) -> None:
        """The controller's safety tasks (forbidden regions, guidance sets, workspaces) drawn
        in the scene (:func:`rcmarm.viz.fixtures3d.draw_fixtures`); :attr:`fixture_handles`."""
        from .fixtures3d import draw_fixtures

        for hs in getattr(self, "fixture_handles", {}).values():
            for h in hs:
                h.remove()
        tasks = getattr(self._ctrl, "tasks", ())
        self.fixture_handles: dict[str, list[Any]] = draw_fixtures(self._server.scene, tasks)
        self._fixture_gizmos()

    def _fixture_gizmos(self) -> None:
        """A small translation gizmo on each placed fixture: dragging it moves the fixture
        (:meth:`move_fixture`)."""
        from .fixtures3d import fixture_anchor

        gizmos = self.__dict__.setdefault("fixture_gizmos", {})
        tasks = {t.name: t for t in getattr(self._ctrl, "tasks", ())}
        for name in [n for n in gizmos if n not in self.fixture_handles]:
            gizmos.pop(name).remove()
        for name in self.fixture_handles:
            p = fixture_anchor(tasks[name])
            if p is None:
                continue
            g = gizmos.get(name)
            if g is None:
                g = gizmos[name] = self._server.scene.add_transform_controls(
                    f"/fixture_gizmos/{name}", scale=0.04, disable_rotations=True,
                    depth_test=False, position=tuple(p))

                def cb(event: Any, name: str = name) -> None:
                    try:
                        self.move_fixture(name, np.asarray(event.target.position, dtype=float))
                    except RcmarmError as e:  # a bad place (NaN from the browser): kept out
                        with self._lock:
                            self._status, self._message = "refused", str(e)
                g.on_update(cb)
            elif not np.allclose(g.position, p):
                g.position = tuple(p)

    def move_fixture(self, name: str, position: ArrayLike) -> None:
        """Move the safety task ``name`` of the controller so that its anchor (centre, point,
        origin, apex) is at ``position`` (3,) [m, base frame], as a drag of its gizmo does: the
        controller is rebuilt with the moved task (same algorithm, parameters, backend) and
        reset at the current q; the drawing follows."""
        from ..control.task_priority import TaskPriority
        from .fixtures3d import fixture_anchor, translate_fixture

        p = np.asarray(position, dtype=float)
        if p.shape != (3,) or not np.isfinite(p).all():
            raise ViewerError(f"a fixture position must be 3 finite numbers, got {position!r}")
        with self._lock:
            ctrl = self._ctrl
            tasks = list(getattr(ctrl, "tasks", ()))
            k = next((i for i, t in enumerate(tasks) if t.name == name), None)
            if not isinstance(ctrl, TaskPriority) or k is None:
                raise ViewerError(f"no fixture {name!r} in the controller")
            anchor = fixture_anchor(tasks[k])
            if anchor is None:
                raise ViewerError(f"{name!r} is not placed in space")
            tasks[k] = translate_fixture(tasks[k], p - anchor)
            self._ctrl = TaskPriority(tasks, algorithm=ctrl.solver, params=ctrl.params,
                                      backend=ctrl.backend)
            self._ctrl.reset(self.robot, self._q)
            self._draw_fixtures()
        self._wake.set()

    def _show_active_fixtures(self) -> None:
        """Colour the safety constraints active at the last step (their row was taken: rank
        > 0 in the step's task reports)."""
        from .fixtures3d import show_active

        if self.fixture_handles:
            st = self.last_step
            active = {rep.name: rep.rank > 0 for rep in st.tasks} if st is not None else {}
            show_active(self.fixture_handles, active)

    def _push_readout(self) -> None:
        self._show_active_fixtures()
        r = self.readout()
        names = self.robot.actuated_joint_names

        def mm(x: float) -> str:
            return "–" if math.isnan(x) else f"{x * 1e3:.3f} mm"

        def deg(x: float) -> str:
            return "–" if math.isnan(x) else f"{math.degrees(x):.3f}°"

        sig = "–" if math.isnan(r.sigma_min) else f"{r.sigma_min:.4g}"
        head = (f"**{'replay' if self._replay is not None else 'live'}** · mode "
                f"`{self.mode or '–'}` · status **{r.status}**")
        if self.driven_frame is not None:
            head += f" · driving `{self.robot.frame_names[self.driven_frame]}`"
        q = self.q
        near = ", ".join(f"⚠ **{n}** = {q[names.index(n)]:.4g}" for n in r.near_limits)
        lines = [head, "",
                 "| | |", "|---|---|",
                 f"| position error | {mm(r.position_error)} |",
                 f"| orientation error | {deg(r.orientation_error)} |",
                 f"| σ_min | {sig} |",
                 f"| RCM drift | {mm(r.rcm_drift)} |",
                 "", f"Near a limit ({NEAR_LIMIT_FRACTION:.0%}): {near or 'none'}"]
        if r.message:
            lines += ["", f"*{r.message}*"]
        text = "\n".join(lines)
        if text != self.readout_markdown.content:
            self.readout_markdown.content = text
        if r.near_limits != self._near_shown:
            self._near_shown = r.near_limits
            for i, sl in enumerate(self.joint_sliders):
                sl.label = (f"⚠ {self._slider_labels[i]}" if names[i] in r.near_limits
                            else self._slider_labels[i])

    # ------------------------------------------------------------------ replay
    def _build_replay(self) -> None:
        rp = self._replay
        assert rp is not None
        s, g = self._server, self._server.gui
        self._replay_target = s.scene.add_frame("/replay/target", axes_length=0.06,
                                                axes_radius=0.003, origin_color=_TARGET_COLOR)
        s.scene.add_label("/replay/target/label", "target", position=(0.0, 0.0, 0.02))
        s.scene.add_line_segments("/replay/path", _polyline(rp.eef[:, :3, 3]), _PATH_COLOR,
                                  thickness=4.0, thickness_units="screen")
        tp = rp.target[:, :3, 3]
        if np.ptp(tp, axis=0).max() > 1e-9:
            s.scene.add_line_segments("/replay/target_path", _polyline(tp), _TARGET_COLOR,
                                      thickness=2.0, thickness_units="screen")
        rp.playback = Playback(g, rp.t, self._show_replay_sample, rp.describe())
        pb = rp.playback
        self.time_slider, self.play_button, self.speed_number = (
            pb.time_slider, pb.play_button, pb.speed_number)
        pb.show(0)

    def _show_replay_sample(self, k: int) -> None:
        rp = self._replay
        assert rp is not None
        with self._lock:
            self._q = rp.q[int(k)].copy()
            self._version += 1

    def _advance_replay(self) -> None:
        assert self._replay is not None and self._replay.playback is not None
        self._replay.playback.advance()


#: [m] The labels' offset from their frames' origins, and the step between the labels of
#: frames closer together than that.
LABEL_GAP = 0.02


def label_positions(points: dict[str, NDArray[np.float64]]) -> dict[str, NDArray[np.float64]]:
    """World positions of frame labels: above each origin (base frame +z) by ``LABEL_GAP``,
    each one a further ``LABEL_GAP`` up for every earlier label whose origin is within
    ``LABEL_GAP`` of its own (coincident frames get stacked labels, never overprinted)."""
    out: dict[str, NDArray[np.float64]] = {}
    placed: list[NDArray[np.float64]] = []
    for key, p in points.items():
        p = np.asarray(p, dtype=float)
        rank = sum(1 for o in placed if np.linalg.norm(o - p) < LABEL_GAP)
        placed.append(p)
        out[key] = p + [0.6 * LABEL_GAP, 0.0, LABEL_GAP * (0.6 + rank)]
    return out


def _polyline(p: NDArray[np.float64], max_points: int = 2000) -> NDArray[np.float64]:
    """Line segments (M, 2, 3) through the points (N, 3), thinned to ``max_points``."""
    if len(p) > max_points:
        p = p[np.unique(np.linspace(0, len(p) - 1, max_points).astype(int))]
    if len(p) < 2:
        p = np.vstack([p, p])
    return np.stack([p[:-1], p[1:]], axis=1)


class _Replay:
    """A saved run (``SimResult.load``) and the replay's clock."""

    def __init__(self, run_dir: Path, summary: dict, arrays: dict[str, np.ndarray],
                 robot: Robot):
        self.run_dir, self.summary = run_dir, summary
        self.t = np.asarray(arrays["t"], dtype=float)
        self.q = np.asarray(arrays["q"], dtype=float)
        self.eef = np.asarray(arrays["eef"], dtype=float)
        self.target = np.asarray(arrays["target"], dtype=float)
        self.rcm = np.asarray(arrays["rcm"], dtype=float)
        self.position_error = arrays.get("position_error")
        self.orientation_error = arrays.get("orientation_error")
        self.sigma_min = arrays.get("sigma_min")
        self.mode = str(summary.get("mode", ""))
        self.playback: Playback | None = None  # the viewer's replay controls, once built

    @property
    def k(self) -> int:
        """The sample shown."""
        return 0 if self.playback is None else self.playback.k

    @property
    def clock(self) -> float:
        return 0.0 if self.playback is None else self.playback.clock

    @property
    def playing(self) -> bool:
        return self.playback is not None and self.playback.playing

    @classmethod
    def load(cls, run_dir: str | os.PathLike, robot: Robot) -> _Replay:
        from ..sim.simulate import SimResult

        d = Path(run_dir)
        res = SimResult.load(d)  # the one reader of run folders (sizes checked first)
        summary = {**res.summary(), "joint_names": list(res.joint_names)}
        arrays = {"t": res.t, "q": res.q, "eef": res.eef, "target": res.target, "rcm": res.rcm,
                  "position_error": res.position_error,
                  "orientation_error": res.orientation_error, "sigma_min": res.sigma_min}
        n = len(arrays["t"])
        shapes = {"t": (n,), "q": (n, robot.n), "eef": (n, 4, 4), "target": (n, 4, 4),
                  "rcm": (n, 3)}
        if n == 0:
            raise ViewerError(f"{d}: the run has no samples")
        for k, shape in shapes.items():
            a = np.asarray(arrays[k])
            if k == "q" and a.ndim == 2 and a.shape[0] == n and a.shape[1] != robot.n:
                raise ViewerError(f"{d}: the run has {a.shape[1]} joints, the model "
                                  f"{robot.name!r} has {robot.n}; give the run's model")
            if a.shape != shape:
                raise ViewerError(f"{d / 'run.npz'}: array {k!r} has shape {a.shape}, "
                                  f"expected {shape}")
            if not np.all(np.isfinite(a)):
                raise ViewerError(f"{d / 'run.npz'}: array {k!r} holds NaN or inf")
        names = summary.get("joint_names")
        if names is not None and list(names) != list(robot.actuated_joint_names):
            raise ViewerError(f"{d}: the run's joints ({', '.join(map(str, names))}) are not "
                              f"the model's ({', '.join(robot.actuated_joint_names)}); give "
                              "the run's model")
        if np.any(np.diff(arrays["t"]) < 0):
            raise ViewerError(f"{d / 'run.npz'}: times are not increasing")
        return cls(d, summary, arrays, robot)

    def describe(self) -> str:
        s = self.summary
        parts = [f"Run `{self.run_dir.name}`: mode `{self.mode or '?'}`, "
                 f"status **{s.get('status', '?')}**, {len(self.t)} samples over "
                 f"{self.t[-1]:.3g} s."]
        if "final_position_error" in s:
            parts.append(f"Final error {float(s['final_position_error']) * 1e3:.3g} mm.")
        return " ".join(parts)

    def readout(self, q: NDArray[np.float64], near: tuple[str, ...]) -> Readout:
        k = self.k

        def at(a: np.ndarray | None) -> float:
            return float(a[k]) if a is not None and len(a) > k else math.nan

        drift = float(np.linalg.norm(self.rcm[k] - self.rcm[0]))
        return Readout(at(self.position_error), at(self.orientation_error),
                       at(self.sigma_min), drift, near, "replay",
                       f"t = {self.t[k]:.3f} s of {self.t[-1]:.3f} s")
