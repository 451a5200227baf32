"""``rcmarm view --scene``: every arm of a :class:`~rcmarm.scene.Scene` in one browser page
(viser), at its base pose in the world frame, with the scene's fixtures; the playback of a
:func:`~rcmarm.scene.simulate_scene` run; fixtures moved by their gizmos (docs/viewer.md,
"Scenes").

The scene graph (world frame, m)::

    /arms/<arm>                    a frame at world_T_base of the arm (its axes: the base)
    /arms/<arm>/robot/<link>       each link's mesh (or capsule sticks), at its pose in the base
    /arms/<arm>/capsules/<name>    the arm's collision capsules (``capsules=True``)
    /arms/<arm>/rcm_point          the RCM point
    /fixtures/<name>               each [[fixture]], drawn in the world frame
    /fixture_gizmos/<name>         its translation gizmo (at its anchor, world frame)
    /tissues/<name>                each [[tissue]] (the MuJoCo plant's soft bodies), at its pose

>>> from rcmarm.scene import load_scene, simulate_scene
>>> scene = load_scene("examples/two_arms_scene.toml")              # doctest: +SKIP
>>> with SceneViewer(scene, port=0, result=simulate_scene(scene)) as v:   # doctest: +SKIP
...     v.play(); v.serve_forever()
"""

from __future__ import annotations

import os
import threading
import warnings
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..control.controller import SlowPathWarning
from ..control.task_priority import TaskPriority
from ..exceptions import RcmarmError, ViewerError
from ..geometry.meshes import capsule_triangles, load_mesh
from ..model.urdf import RcmarmWarning
from ..scene import Scene, SceneResult, load_scene, scene_margins, simulate_scene
from .arm3d import (
    add_link_meshes,
    add_stage,
    arm_geometry,
    geometry_points,
    node_name,
    set_link_poses,
    wxyz,
)
from .fixtures3d import draw_fixtures, fixture_anchor, show_active, translate_fixture
from .playback import Playback
from .server import _check_host, serve_until_closed, start_server, stop_server

if TYPE_CHECKING:  # pragma: no cover
    import viser

__all__ = ["SceneViewer"]

F = NDArray[np.float64]

_CAPSULE_COLOR = (40, 170, 90)
_RCM_COLOR = (220, 30, 30)


class SceneViewer:
    """Every arm of ``scene`` drawn in the world frame, its fixtures, and the playback of a run.

    Args:
        scene: a :class:`~rcmarm.scene.Scene`, or the path of a scene TOML.
        host, port: where to serve (port 0: a free one; see :attr:`port`); any non-loopback
            host warns (the page has no login).
        result: a :func:`~rcmarm.scene.simulate_scene` run of this scene to play (a "Replay"
            panel: time slider, Play, speed); without one the arms stand at their ``q0``.
        targets, max_time: what the "Simulate" button (:meth:`simulate`) runs the scene
            with (``simulate_scene(scene, targets, max_time)``; default: the arms' own targets;
            the time of ``result`` when one is given, else 5 s).
        capsules: draw each arm's collision capsules (half-transparent green; red at the
            samples where the arm's arm-arm avoidance acts).
        scene_rate: scene updates per second [Hz] (the playback's clock).
        verbose: let viser print its banner.

    Raises:
        ViewerError: the port is in use, the run does not fit the scene (arms, joints).
        SceneError: a malformed scene file (:func:`~rcmarm.scene.load_scene`).
        MissingDependencyError: viser is not installed.

    The arms' configurations are :attr:`q` (per arm name); :meth:`move_fixture` moves a
    fixture (world frame) in the task of every arm that has it, as its gizmo does.
    """

    def __init__(self, scene: Scene | str | os.PathLike, host: str = "127.0.0.1",
                 port: int = 8080, *, result: SceneResult | None = None,
                 targets: Mapping[str, ArrayLike] | None = None, max_time: float = 5.0,
                 capsules: bool = False, scene_rate: float = 30.0, verbose: bool = False):
        if not isinstance(scene, Scene):
            p = Path(scene)
            if not p.is_file():
                raise ViewerError(f"scene file not found: {p}")
            with warnings.catch_warnings():  # missing meshes: said once by the viewer
                warnings.filterwarnings("ignore", message=r".*mesh file\(s\) not found",
                                        category=RcmarmWarning)
                scene = load_scene(p)
        self.scene: Scene = scene
        if result is not None:
            _check_result(scene, result)
        self.result = result
        self.targets = dict(targets) if targets is not None else None
        mt = float(result.t[-1]) if result is not None and result.t[-1] > 0 else max_time
        if not (isinstance(mt, (int, float)) and np.isfinite(mt) and mt > 0):
            raise ViewerError(f"max_time must be a positive number of seconds, got {mt!r}")
        self.max_time = float(mt)
        self._sim_lock = threading.Lock()  # one simulation or fixture move at a time
        self._sim_thread: threading.Thread | None = None
        if not (isinstance(scene_rate, (int, float)) and np.isfinite(scene_rate)
                and scene_rate > 0):
            raise ViewerError(f"scene_rate must be a positive number of Hz, got {scene_rate!r}")
        self.scene_rate = float(scene_rate)
        _check_host(host, port)
        self._lock = threading.RLock()
        self._q = {a.name: a.q0.copy() for a in scene.arms}
        self._version = 0
        self._pushed = -1
        self._stop = threading.Event()
        self._closed = False
        self._verbose = verbose
        self.playback: Playback | None = None
        #: every constraint's margin d − d_safe [m] over the run (``scene_margins``), by name
        self.margins: dict[str, F] = {}
        self.message = ""
        self._server = start_server(host, port, "rcmarm · scene of " + ", ".join(
            a.name for a in scene.arms), verbose)
        try:
            self.host, self.port = host, int(self._server.get_port())
            self._build_arms(capsules)
            self._build_gui()
            self._draw_fixtures()
            self._draw_tissues()
            if result is not None:
                self._set_result(result)
            self._push(force=True)
        except BaseException:
            self._server.stop()
            raise
        self._thread = threading.Thread(target=self._loop, name="rcmarm-scene-view",
                                        daemon=True)
        self._thread.start()

    # ------------------------------------------------------------------ public API
    @property
    def url(self) -> str:
        """The page's address, e.g. ``http://127.0.0.1:8080``."""
        host = "localhost" if self.host in ("0.0.0.0", "::") else self.host
        return f"http://[{host}]:{self.port}" if ":" in host else f"http://{host}:{self.port}"

    @property
    def server(self) -> viser.ViserServer:
        """The underlying :class:`viser.ViserServer`."""
        return self._server

    @property
    def q(self) -> dict[str, F]:
        """Every arm's configuration shown, by arm name ((n,) each, a copy)."""
        with self._lock:
            return {k: v.copy() for k, v in self._q.items()}

    def set_q(self, name: str, q: ArrayLike) -> None:
        """Show arm ``name`` at ``q`` (n,) (checked: shape, finite)."""
        arm = self.scene.arm(name)
        qa = arm.robot.check_q(q)
        with self._lock:
            self._q[name] = qa.copy()
            self._version += 1

    def refresh(self) -> None:
        """Push the current configurations to the scene now (the scene thread does it at
        ``scene_rate``)."""
        self._push(force=True)

    def fixture_position(self, name: str) -> F:
        """The anchor (centre, point, origin, apex; :func:`~rcmarm.viz.fixtures3d.
        fixture_anchor`) of fixture ``name`` (3,) [m, world frame]."""
        arm, task = self._fixture_task(name)
        p = fixture_anchor(task)
        if p is None:  # pragma: no cover - every drawn fixture is placed
            raise ViewerError(f"{name!r} is not placed in space")
        return arm.base[:3, :3] @ p + arm.base[:3, 3]

    def move_fixture(self, name: str, position: ArrayLike) -> None:
        """Move fixture ``name`` so that its anchor is at ``position`` (3,) [m, world frame],
        as a drag of its gizmo does: in every arm that has it, its task is translated by the
        move expressed in that arm's base frame (``R_baseᵀ Δ``) and the arm's controller is
        rebuilt with it (same algorithm, parameters, backend); the scene's fixture table, the
        drawing and the gizmo follow. A run being played was simulated with the old place:
        run the scene again to see the new one act."""
        p = np.asarray(position, dtype=float)
        if p.shape != (3,) or not np.isfinite(p).all():
            raise ViewerError(f"a fixture position must be 3 finite numbers, got {position!r}")
        with self._sim_lock, self._lock:
            k = self._fixture_index(name)
            fx = self.scene.fixtures[k]
            delta = p - self.fixture_position(name)
            for arm_name, task_name in fx.tasks.items():
                arm = self.scene.arm(arm_name)
                ctrl = arm.controller
                tasks = list(ctrl.tasks)
                i = next(j for j, t in enumerate(tasks) if t.name == task_name)
                tasks[i] = translate_fixture(tasks[i], arm.base[:3, :3].T @ delta)
                arm.controller = TaskPriority(tasks, algorithm=ctrl.solver, params=ctrl.params,
                                              backend=ctrl.backend)
            self.scene.fixtures[k] = fx.translated(delta)
            self._draw_fixtures()
            if self.playback is not None:
                self._show_active(self.playback.k)
                self.message = (f"{name} moved: the run shown (and its margins) was simulated "
                                "with the fixtures where they were")
            self._version += 1  # the status panel is refreshed with the next push

    def simulate(self) -> SceneResult:
        """Run the scene again (``simulate_scene(scene, targets, max_time)``, with the
        fixtures where they are now) and play the new run from its start, as the "Simulate"
        button does. Returns the run."""
        with self._sim_lock:
            with warnings.catch_warnings():  # the numpy safety step: known, not news here
                warnings.simplefilter("ignore", SlowPathWarning)
                result = simulate_scene(self.scene, self.targets, max_time=self.max_time)
            self._set_result(result)
            self.message = ""
        return result

    def _set_result(self, result: SceneResult) -> None:
        """Play ``result`` (replacing the run played, if any)."""
        margins = scene_margins(self.scene, result)
        with self._lock:
            if self.playback is not None:
                self.playback.remove()
            self.result, self.margins = result, margins
            self.playback = Playback(self._server.gui, result.t, self._show_sample,
                                     self._describe(result))
            self.playback.show(0)

    def _on_simulate(self, _event: Any) -> None:
        if self._sim_thread is not None and self._sim_thread.is_alive():
            return  # one at a time

        def say(message: str | None) -> None:
            with self._lock:
                if message is not None:
                    self.message = message
                self._version += 1  # the status panel is refreshed with the next push

        def run() -> None:
            self.simulate_button.disabled = True
            say(f"simulating {self.max_time:g} s...")
            try:
                self.simulate()
            except RcmarmError as e:  # a target refused, say: shown, still serving
                say(f"simulation failed: {e}")
            finally:
                self.simulate_button.disabled = False
                say(None)

        self._sim_thread = threading.Thread(target=run, name="rcmarm-scene-simulate",
                                            daemon=True)
        self._sim_thread.start()

    def play(self, playing: bool = True) -> None:
        """Start (or with False pause) the playback."""
        pb = self._need_playback()
        if playing != pb.playing:
            pb.play_button.value = True  # a click toggles

    @property
    def playing(self) -> bool:
        return self.playback is not None and self.playback.playing

    def set_time(self, t: float) -> None:
        """Show the run at time ``t`` [s] (clamped to the run)."""
        self._need_playback().set_time(t)

    @property
    def time(self) -> float | None:
        """The time [s] of the sample shown, None without a run."""
        return None if self.playback is None else float(self.playback.t[self.playback.k])

    def serve_forever(self) -> None:
        """Block until :meth:`close` is called (from another thread) or Ctrl-C."""
        serve_until_closed(self._stop, self.close)

    def close(self) -> None:
        """Stop the scene thread and the server (idempotent)."""
        if self._closed:
            return
        self._closed = True
        self._stop.set()
        if self._sim_thread is not None:
            self._sim_thread.join(timeout=60.0)  # a simulation is not interrupted
        if self._thread is not threading.current_thread():
            self._thread.join(timeout=5.0)
        stop_server(self._server)

    @property
    def closed(self) -> bool:
        return self._closed

    def __enter__(self) -> SceneViewer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        state = "closed" if self._closed else self.url
        return f"SceneViewer({[a.name for a in self.scene.arms]}, {state})"

    # ------------------------------------------------------------------ building
    def _build_arms(self, capsules: bool) -> None:
        s = self._server
        self.arm_nodes: dict[str, Any] = {}
        self.link_meshes: dict[str, dict[int, Any]] = {}
        self.capsule_meshes: dict[str, dict[str, Any]] = {}
        self.rcm_spheres: dict[str, Any] = {}
        notes = []
        pts = []
        for arm in self.scene.arms:
            node = f"/arms/{node_name(arm.name)}"
            geometry = arm_geometry(arm.robot)
            if geometry.missing:
                notes.append(geometry.missing)
            X = arm.robot.fk(arm.q0)
            pts.append(geometry_points(geometry, X, arm.base))
            self.arm_nodes[arm.name] = s.scene.add_frame(
                node, wxyz=tuple(wxyz(arm.base[:3, :3])), position=tuple(arm.base[:3, 3]),
                axes_length=0.06, axes_radius=0.003)
            s.scene.add_label(f"{node}/label", arm.name, position=(0.0, 0.0, 0.03))
            self.link_meshes[arm.name] = add_link_meshes(s.scene, arm.robot, geometry,
                                                         f"{node}/robot")
            self.capsule_meshes[arm.name] = {}
            if capsules:
                for c in arm.capsules:
                    tris = capsule_triangles(np.asarray(c.a), np.asarray(c.b),
                                             max(c.radius, 1e-4))
                    v = np.ascontiguousarray(tris.reshape(-1, 3), dtype=np.float32)
                    self.capsule_meshes[arm.name][c.name] = s.scene.add_mesh_simple(
                        f"{node}/capsules/{node_name(c.name)}", v,
                        np.arange(len(v), dtype=np.uint32).reshape(-1, 3),
                        color=_CAPSULE_COLOR, opacity=0.45, side="double",
                        cast_shadow=False, receive_shadow=False)
            assert arm.robot.arm is not None  # a scene's arms have an arm description
            self.rcm_spheres[arm.name] = s.scene.add_icosphere(
                f"{node}/rcm_point", radius=0.008, color=_RCM_COLOR, cast_shadow=False)
        if notes:
            warnings.warn(notes[0] + (f" (and {len(notes) - 1} more arm(s))"
                                      if len(notes) > 1 else ""), RcmarmWarning, stacklevel=3)
        allp = np.concatenate(pts)
        add_stage(s, allp.min(axis=0), allp.max(axis=0))

    def _build_gui(self) -> None:
        g = self._server.gui
        with g.add_folder("Scene", order=1.0):
            rows = "\n".join(
                f"| `{a.name}` | {a.robot.name} | {np.round(a.base[:3, 3], 4).tolist()} |"
                for a in self.scene.arms)
            g.add_markdown("| arm | model | base [m] |\n|---|---|---|\n" + rows)
            self.meshes_checkbox = g.add_checkbox("Meshes", True)
            self.capsules_checkbox = g.add_checkbox(
                "Capsules", True, disabled=not any(self.capsule_meshes.values()))
            self.simulate_button = g.add_button(
                "Simulate", hint="run the scene again with the fixtures where they are now, "
                                 "and play it")
            self.status_markdown = g.add_markdown("")
        self.simulate_button.on_click(self._on_simulate)

        @self.meshes_checkbox.on_update
        def _(_event: Any) -> None:
            for hs in self.link_meshes.values():
                for h in hs.values():
                    h.visible = bool(self.meshes_checkbox.value)

        @self.capsules_checkbox.on_update
        def _(_event: Any) -> None:
            for hs in self.capsule_meshes.values():
                for h in hs.values():
                    h.visible = bool(self.capsules_checkbox.value)

    def _fixture_index(self, name: str) -> int:
        for k in range(len(self.scene.fixtures)):
            if self._fixture_name(k) == name:
                return k
        raise ViewerError(f"no fixture {name!r} in the scene (fixtures: "
                          f"{', '.join(self.fixture_names) or 'none'})")

    def _fixture_name(self, k: int) -> str:
        """A fixture's name: its task's in the first arm that has it (made unique with
        ``@k`` when two fixtures of different arms share it)."""
        fx = self.scene.fixtures[k]
        earlier = {f.name for f in self.scene.fixtures[:k]}
        return fx.name if fx.name not in earlier else f"{fx.name}@{k}"

    @property
    def fixture_names(self) -> list[str]:
        """The scene's fixtures, in the file's order (the names of :meth:`move_fixture`)."""
        return [self._fixture_name(k) for k in range(len(self.scene.fixtures))]

    def _fixture_task(self, name: str) -> tuple[Any, Any]:
        fx = self.scene.fixtures[self._fixture_index(name)]
        arm_name, task_name = next(iter(fx.tasks.items()))
        arm = self.scene.arm(arm_name)
        return arm, next(t for t in arm.controller.tasks if t.name == task_name)

    def _draw_tissues(self) -> None:
        """The scene's tissues (the MuJoCo plant's soft bodies, ``[[tissue]]``) in the world
        frame, in their colour: a box, a sphere or the mesh's triangles (in the tissue frame
        times its scale), each a node at the tissue's pose (:attr:`tissue_handles`)."""
        api = self._server.scene
        #: each tissue's scene node, by name
        self.tissue_handles: dict[str, Any] = {}
        for t in self.scene.tissues:
            node = f"/tissues/{node_name(t.name)}"
            r, g, b = (int(round(255 * c)) for c in t.rgba[:3])
            q = wxyz(t.pose[:3, :3])
            rot = (float(q[0]), float(q[1]), float(q[2]), float(q[3]))
            at = (float(t.pose[0, 3]), float(t.pose[1, 3]), float(t.pose[2, 3]))
            alpha = float(t.rgba[3])
            h: Any
            if t.shape == "box":
                assert t.size is not None
                h = api.add_box(node, dimensions=t.size, color=(r, g, b), opacity=alpha,
                                wxyz=rot, position=at)
            elif t.shape == "sphere":
                assert t.radius is not None
                h = api.add_icosphere(node, radius=float(t.radius), color=(r, g, b),
                                      opacity=alpha, wxyz=rot, position=at)
            else:
                assert t.mesh is not None
                soup = load_mesh(t.mesh) * np.asarray(t.scale)
                h = api.add_mesh_simple(node, soup.reshape(-1, 3).astype(np.float32),
                                        np.arange(3 * len(soup), dtype=np.int32).reshape(-1, 3),
                                        color=(r, g, b), opacity=alpha, wxyz=rot, position=at)
            self.tissue_handles[t.name] = h

    def _draw_fixtures(self) -> None:
        """Each fixture once, in the world frame (its task in the first arm that has it,
        drawn through that arm's base pose), and its translation gizmo."""
        for hs in getattr(self, "fixture_handles", {}).values():
            for h in hs:
                h.remove()
        self.fixture_handles: dict[str, list[Any]] = {}
        gizmos: dict[str, Any] = self.__dict__.setdefault("fixture_gizmos", {})
        for name in self.fixture_names:
            arm, task = self._fixture_task(name)
            drawn = draw_fixtures(self._server.scene, [task.replace(name=name)], base=arm.base)
            self.fixture_handles.update(drawn)
            if name not in drawn:
                continue
            p = self.fixture_position(name)
            g = gizmos.get(name)
            if g is None:
                g = gizmos[name] = self._server.scene.add_transform_controls(
                    f"/fixture_gizmos/{node_name(name)}", scale=0.06, disable_rotations=True,
                    depth_test=False, position=tuple(p))

                def cb(event: Any, name: str = name) -> None:
                    try:
                        self.move_fixture(name, np.asarray(event.target.position, dtype=float))
                    except RcmarmError as e:  # a bad place (NaN from the browser): kept out
                        with self._lock:
                            self.message = str(e)
                            self._version += 1
                        event.target.position = tuple(self.fixture_position(name))
                g.on_update(cb)
            elif not np.allclose(g.position, p):
                g.position = tuple(p)

    # ------------------------------------------------------------------ playback
    @staticmethod
    def _describe(result: SceneResult) -> str:
        st = ", ".join(f"`{k}` {v}" for k, v in result.status.items())
        return (f"Scene run: {len(result.t)} samples over {result.t[-1]:.3g} s; {st}. Active "
                "constraints are drawn red.")

    def _need_playback(self) -> Playback:
        if self.playback is None:
            raise ViewerError("no run to play (give result=simulate_scene(scene))")
        return self.playback

    def _show_sample(self, k: int) -> None:
        assert self.result is not None
        with self._lock:
            for name in self._q:
                self._q[name] = np.asarray(self.result.q[name][k], dtype=float).copy()
            self._version += 1
        self._show_active(k)

    def active_fixtures(self, k: int) -> dict[str, bool]:
        """Per fixture, whether its rows entered the solve of any arm at sample ``k`` of the
        run (``SceneResult.active``); all False without a run."""
        out = {}
        for i, fx in enumerate(self.scene.fixtures):
            on = False
            if self.result is not None:
                for arm_name, task_name in fx.tasks.items():
                    a = self.result.active.get(arm_name, {}).get(task_name)
                    on |= a is not None and bool(a[k])
            out[self._fixture_name(i)] = on
        return out

    def _show_active(self, k: int) -> None:
        show_active(self.fixture_handles, self.active_fixtures(k))
        # an arm whose arm-arm avoidance acts at this sample: its capsules red
        caps = {a: list(hs.values()) for a, hs in self.capsule_meshes.items() if hs}
        if caps and self.result is not None:
            show_active(caps, {a: bool(self.result.active.get(a, {}).get(
                "arm_avoidance", np.zeros(k + 1, dtype=bool))[k]) for a in caps})

    # ------------------------------------------------------------------ the scene thread
    def _push(self, force: bool = False) -> None:
        with self._lock:
            Q, v = {k: q.copy() for k, q in self._q.items()}, self._version
        if not force and v == self._pushed:
            return
        with self._server.atomic():
            for arm in self.scene.arms:
                X = arm.robot.fk(Q[arm.name])
                set_link_poses(self.link_meshes[arm.name], X)
                for c in arm.capsules:
                    h = self.capsule_meshes[arm.name].get(c.name)
                    if h is not None:
                        h.wxyz, h.position = wxyz(X[c.frame, :3, :3]), X[c.frame, :3, 3]
                assert arm.robot.arm is not None
                self.rcm_spheres[arm.name].position = X[arm.robot.arm.rcm_frame, :3, 3]
        self._pushed = v
        text = self.status_text()
        if self.status_markdown.content != text:
            self.status_markdown.content = text

    def status_text(self) -> str:
        """The status panel: at the sample shown, every constraint's margin to d_safe (from
        the run's q, as ``rcmarm simulate --scene`` reports them) and the last message."""
        lines = []
        if self.playback is not None and self.margins:
            k = self.playback.k
            lines += [f"At t = {self.playback.t[k]:.3f} s, margin to d_safe:", "",
                      "| constraint | mm |", "|---|---|"]
            lines += [f"| {name} | {1e3 * float(m[k]):.3f} |" for name, m in self.margins.items()]
        if self.message:
            lines += ["", f"*{self.message}*"]
        return "\n".join(lines)

    def _loop(self) -> None:
        period = 1.0 / self.scene_rate
        warned = False
        while not self._stop.wait(period):
            try:
                if self.playback is not None:
                    self.playback.advance()
                self._push()
            except Exception as e:  # keep serving: one failed update is not the end
                if self._stop.is_set():
                    return
                if not warned:
                    warned = True
                    warnings.warn(f"scene update failed ({type(e).__name__}: {e}); still "
                                  "serving", RcmarmWarning, stacklevel=2)


def _check_result(scene: Scene, result: SceneResult) -> None:
    """ViewerError unless ``result`` is a run of ``scene``'s arms (names, joints, samples)."""
    names = [a.name for a in scene.arms]
    if not isinstance(result, SceneResult):
        raise ViewerError(f"result must be a SceneResult (simulate_scene), got {result!r}")
    if sorted(result.q) != sorted(names):
        raise ViewerError(f"the run's arms ({', '.join(result.q)}) are not the scene's "
                          f"({', '.join(names)})")
    t = np.asarray(result.t, dtype=float)
    if t.ndim != 1 or len(t) == 0 or not np.all(np.isfinite(t)) or np.any(np.diff(t) < 0):
        raise ViewerError("the run's times must be finite and increasing, at least one sample")
    for a in scene.arms:
        q = np.asarray(result.q[a.name])
        if q.shape != (len(t), a.robot.n) or not np.all(np.isfinite(q)):
            raise ViewerError(f"arm {a.name!r}: the run's q has shape {q.shape}, expected "
                              f"({len(t)}, {a.robot.n}), finite")
