"""The dressing of ``replay.html`` (``cowlift run --out``): what a person looks at first.

Added to the Meshcat recording of one transport before it is saved (:func:`dress_replay`):

- **the camera**, framed on the cell from the partner's side: the target c is the centre of the
  bounding box B of the robot's links (their origins at 12 instants of the transport), the
  planned and executed TCP paths and the handle path; the camera sits at c + d·(cos ε·û + sin ε·ẑ), with û the
  horizontal direction from the TCP to the handle (the lip's far end, where the partner stands),
  ε = 25° of elevation and d = r / tan(φ/2), r the half-diagonal of B (its points padded by PAD_M = 0.15 m: the links have size) and φ = 75° Meshcat's
  vertical field of view, so that B fits in the view;
- **the partner's hand** (a sphere at the handle, p_H(q) by forward kinematics of the logged
  joints) and **the partner's force** f_H as an arrow from the hand, of length
  |f_H|·:data:`ARROW_M_PER_N` [m/N], both animated with the recording;
- **the planned TCP path** (dark) and **the executed TCP path** (red) as lines;
- **σ on screen**: an overlay with σ(t) over the transport and a cursor at the replay's time
  (:func:`sigma_overlay`, put into the saved HTML by :func:`with_overlay`).
"""

from __future__ import annotations

import math

import numpy as np

ROOT = "/cowlift"
ARROW_M_PER_N = 0.006
HAND_RADIUS_M = 0.045
ELEVATION_RAD = math.radians(25.0)
FOV_RAD = math.radians(75.0)
FRAME_MARGIN = 1.0
PAD_M = 0.15
ANIMATION_FPS = 32.0
PATH_POINTS = 400


def _decimated(n: int, count: int) -> np.ndarray:
    return np.unique(np.linspace(0, n - 1, min(n, count)).round().astype(int))


def handle_positions(planner, q: np.ndarray) -> np.ndarray:
    """p_H(q) [m, world] of the lip's handle frame for each joint row of ``q`` (the planning
    plant, the part held by the gripper)."""
    plant, ctx, frame = planner.plant, planner.plant_context, planner.model.handle_frame
    out = np.empty((len(q), 3))
    for i, row in enumerate(q):
        plant.SetPositions(ctx, row)
        out[i] = frame.CalcPoseInWorld(ctx).translation()
    return out


def body_positions(planner, q: np.ndarray) -> np.ndarray:
    """Origins [m, world] of every body of the planning plant (robot links, gripper, part) for
    each joint row of ``q``, stacked."""
    plant, ctx = planner.plant, planner.plant_context
    bodies = [plant.get_body(i) for i in plant.GetBodyIndices(planner.model.robot)]
    out = []
    for row in q:
        plant.SetPositions(ctx, row)
        out += [b.EvalPoseInWorld(ctx).translation() for b in bodies]
    return np.array(out)


def camera_pose(points: np.ndarray, toward: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(camera position, target) [m, world] framing ``points`` (N×3) from the horizontal
    direction ``toward`` (module docstring)."""
    lo, hi = points.min(axis=0) - PAD_M, points.max(axis=0) + PAD_M
    target = (lo + hi) / 2
    radius = max(float(np.linalg.norm(hi - lo)) / 2, 0.5)
    u = np.array([toward[0], toward[1], 0.0])
    u = u / np.linalg.norm(u) if np.linalg.norm(u) > 1e-9 else np.array([1.0, 0.0, 0.0])
    d = FRAME_MARGIN * radius / math.tan(FOV_RAD / 2)
    eye = target + d * (math.cos(ELEVATION_RAD) * u + np.array([0, 0, math.sin(ELEVATION_RAD)]))
    return eye, target


def _cone(n: int = 16) -> tuple[np.ndarray, np.ndarray]:
    """A unit cone along +z from z = 0.8 (radius 0.035) to its tip at z = 1 (arrow head)."""
    ang = np.linspace(0, 2 * np.pi, n, endpoint=False)
    ring = np.column_stack([0.035 * np.cos(ang), 0.035 * np.sin(ang), np.full(n, 0.8)])
    verts = np.vstack([ring, [0, 0, 1.0], [0, 0, 0.8]])
    faces = [[i, (i + 1) % n, n] for i in range(n)] + [[(i + 1) % n, i, n + 1] for i in range(n)]
    return verts.T.copy(order="F"), np.array(faces, dtype=np.int32).T.copy(order="F")


def _rotation_z_to(f: np.ndarray):
    from pydrake.math import RotationMatrix

    n = float(np.linalg.norm(f))
    if n < 1e-9:
        return RotationMatrix()
    return RotationMatrix.MakeFromOneVector(f / n, 2)


def dress_replay(meshcat, run, planner) -> dict:
    """Add the camera, the hand and force arrow, the paths to ``meshcat``'s recording of
    ``run`` and publish it again (module docstring); returns the framing (camera, target)."""
    from pydrake.geometry import Cylinder, Rgba, Sphere
    from pydrake.math import RigidTransform

    log = run.log
    t = np.asarray(log["t_s"], float)
    q = np.column_stack([log[f"q{i}_rad"] for i in range(1, 7)])
    tcp = np.column_stack([log["tcp_x_m"], log["tcp_y_m"], log["tcp_z_m"]])
    force = np.column_stack([log["human_fx_N"], log["human_fy_N"], log["human_fz_N"]])
    planned = planner.tcp_positions(run.planned.path)
    idx = _decimated(len(t), PATH_POINTS)
    hand = handle_positions(planner, q[idx])
    links = body_positions(planner, q[_decimated(len(t), 12)])
    eye, target = camera_pose(np.vstack([links, planned, tcp[idx], hand]),
                              np.mean(hand - tcp[idx], axis=0))
    meshcat.SetCameraPose(eye, target)
    meshcat.SetLine(f"{ROOT}/planned_tcp_path", planned.T.copy(order="F"), 2.0,
                    Rgba(0.15, 0.15, 0.15, 1.0))
    meshcat.SetLine(f"{ROOT}/executed_tcp_path", tcp[idx].T.copy(order="F"), 3.0,
                    Rgba(0.85, 0.2, 0.1, 1.0))
    meshcat.SetObject(f"{ROOT}/partner_hand", Sphere(HAND_RADIUS_M), Rgba(0.93, 0.72, 0.55, 1))
    meshcat.SetObject(f"{ROOT}/partner_force/shaft", Cylinder(0.012, 0.8),
                      Rgba(0.1, 0.35, 0.9, 1.0))
    meshcat.SetTransform(f"{ROOT}/partner_force/shaft", RigidTransform([0, 0, 0.4]))
    verts, faces = _cone()
    meshcat.SetTriangleMesh(f"{ROOT}/partner_force/head", verts, faces, Rgba(0.1, 0.35, 0.9, 1))
    anim = meshcat.get_mutable_recording()
    frames = _decimated(len(t), max(2, int((t[-1] - t[0]) * ANIMATION_FPS) + 1))
    hand_all = handle_positions(planner, q[frames])
    for k, i in enumerate(frames):
        frame = anim.frame(float(t[i]))
        p = hand_all[k]
        anim.SetTransform(frame, f"{ROOT}/partner_hand", RigidTransform(p))
        anim.SetTransform(frame, f"{ROOT}/partner_force",
                          RigidTransform(_rotation_z_to(force[i]), p))
        length = max(float(np.linalg.norm(force[i])) * ARROW_M_PER_N, 1e-3)
        anim.SetProperty(frame, f"{ROOT}/partner_force", "scale", [1.0, 1.0, length])
    meshcat.PublishRecording()
    return {"camera_m": eye.tolist(), "target_m": target.tolist()}


def sigma_overlay(t_s: np.ndarray, sigma: np.ndarray, width_px: int = 300,
                  height_px: int = 90) -> str:
    """An HTML overlay: σ(t) as an SVG polyline (0…1 over the transport's duration) with a
    cursor and the value at the replay's time (read from Meshcat's animator, every frame)."""
    t_s = np.asarray(t_s, float)
    sigma = np.asarray(sigma, float)
    idx = _decimated(len(t_s), 300)
    t0, t1 = float(t_s[0]), float(t_s[-1]) if t_s[-1] > t_s[0] else float(t_s[0]) + 1.0
    xs = (t_s[idx] - t0) / (t1 - t0) * width_px
    ys = (1.0 - np.clip(sigma[idx], 0, 1)) * height_px
    pts = " ".join(f"{x:.1f},{y:.1f}" for x, y in zip(xs, ys, strict=True))
    samples = ",".join(f"[{t_s[i]:.3f},{sigma[i]:.3f}]" for i in idx)
    return f"""
<div id="cowlift-sigma" style="position:fixed;left:12px;bottom:12px;padding:6px 8px;
 background:rgba(255,255,255,0.85);font:13px sans-serif;border-radius:4px;z-index:10">
 <div>speed override σ = <b id="cowlift-sigma-value">–</b> (t = <span id="cowlift-t">0.0</span> s)
 </div>
 <svg width="{width_px}" height="{height_px}" style="display:block;border:1px solid #999">
  <polyline points="{pts}" fill="none" stroke="#1f77b4" stroke-width="2"/>
  <line id="cowlift-cursor" x1="0" y1="0" x2="0" y2="{height_px}" stroke="#d62728"/>
 </svg>
</div>
<script>
(function () {{
  var S = [{samples}], t0 = {t0}, t1 = {t1}, W = {width_px};
  function tick() {{
    var a = window.viewer && viewer.animator, t = t0;
    if (a && a.actions.length) t = Math.min(t1, t0 + a.actions[0].time);
    var k = 0; while (k + 1 < S.length && S[k + 1][0] <= t) k++;
    document.getElementById("cowlift-sigma-value").textContent = S[k][1].toFixed(2);
    document.getElementById("cowlift-t").textContent = (t - t0).toFixed(1);
    var x = (t - t0) / (t1 - t0) * W;
    var c = document.getElementById("cowlift-cursor");
    c.setAttribute("x1", x); c.setAttribute("x2", x);
    requestAnimationFrame(tick);
  }}
  requestAnimationFrame(tick);
}})();
</script>
"""


def with_overlay(html: str, overlay: str) -> str:
    """``html`` (Meshcat's StaticHtml) with ``overlay`` before its closing body tag."""
    at = html.rfind("</body>")
    return html[:at] + overlay + html[at:] if at >= 0 else html + overlay
