"""Every geometry backend against Pinocchio FK and coal distances, on the same random states."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pinocchio as pin
import pytest
import torch

from toolkit import CoupledSystem
from toolkit.geometry import NumpyDistances, NumpyKinematics
from toolkit.geometry.casadi_kinematics import frame_pose, log6
from toolkit.geometry.lie import log3, log6_linear
from toolkit.geometry.ops import NUMPY, torch_ops
from toolkit.geometry.primitives import segment_distance, signed_distance
from toolkit.geometry.torch_distances import TorchDistances
from toolkit.geometry.torch_kinematics import TorchKinematics

BACKENDS = ("numpy", "torch", "casadi")
FRAMES = ("grasp_robot", "grasp_human", "tool0", "human_forearm")


@pytest.fixture(scope="module", params=["supine", "seated"])
def scene(request) -> tuple[CoupledSystem, np.ndarray, np.ndarray]:
    """A scene's system, 30 random states in the limits, and coal's distances at each."""
    system: CoupledSystem = request.getfixturevalue(request.param)
    m = system.model
    rng = np.random.default_rng(11)
    X = np.concatenate(
        [
            rng.uniform(m.x_lower, m.x_upper, (20, 10)),
            system.rest_state() + rng.normal(0, 0.2, (10, 10)),
        ]
    )
    return system, X, np.array([m.distances(x) for x in X])


def backend_frame_poses(
    system: CoupledSystem, X: np.ndarray, backend: str, frame: str
) -> np.ndarray:
    """World poses (N, 4, 4) of ``frame`` from one backend."""
    tree = system.model.tree
    spec = tree.frames[frame]
    if backend == "numpy":
        return NumpyKinematics(tree).transform_frame_to_world(X, spec)
    if backend == "torch":
        poses = TorchKinematics.from_tree(tree).poses(torch.as_tensor(X)).numpy()
        return poses[:, spec.joint] @ spec.placement
    x = ca.SX.sym("x", 10)
    R, p = frame_pose(tree, spec, x)
    f = ca.Function("T", [x], [ca.vertcat(ca.horzcat(R, p), ca.DM([[0, 0, 0, 1]]))])
    return np.array([np.array(f(xi)) for xi in X])


@pytest.mark.parametrize("backend", BACKENDS)
def test_frame_poses_equal_pinocchio(scene, backend):
    system, X, _ = scene
    m = system.model
    for frame in FRAMES:
        T = backend_frame_poses(system, X, backend, frame)
        fid = m.model.getFrameId(frame)
        for i, x in enumerate(X):
            pin.framesForwardKinematics(m.model, m.data, m.q_from_x(x))
            assert np.abs(m.data.oMf[fid].homogeneous - T[i]).max() < 1e-9, (frame, i)


@pytest.mark.parametrize("backend", ["numpy", "torch"])
def test_joint_poses_equal_pinocchio(scene, backend):
    system, X, _ = scene
    m = system.model
    if backend == "numpy":
        R, p = NumpyKinematics(m.tree).joint_transforms(X)
    else:
        T = TorchKinematics.from_tree(m.tree).poses(torch.as_tensor(X)).numpy()
        R, p = T[..., :3, :3], T[..., :3, 3]
    for i, x in enumerate(X):
        pin.forwardKinematics(m.model, m.data, m.q_from_x(x))
        for j in range(1, m.model.njoints):
            assert np.abs(m.data.oMi[j].rotation - R[i, j]).max() < 1e-9
            assert np.abs(m.data.oMi[j].translation - p[i, j]).max() < 1e-9


@pytest.mark.parametrize("backend", ["numpy", "torch"])
def test_pair_distances_against_coal(scene, backend):
    """NumPy's bounding capsules never read above coal; PyTorch's surface points bracket it (by
    pair kind: points of a body are never nearer than the body; round pairs are exact; mesh
    pairs use bounding capsules)."""
    system, X, C = scene
    m = system.model
    cs = m.collision_set
    assert len(cs.pairs) == len(m.pairs) == C.shape[1]
    free = C > 1e-3  # coal's penetration depths of meshes are not comparable
    if backend == "numpy":
        D = NumpyDistances.from_model(m).pair_distances(X)
        assert np.all(D[free] <= C[free] + 1e-9)
        assert np.median(C[free] - D[free]) < 0.03  # and not uselessly loose
        return
    kin = TorchKinematics.from_tree(m.tree)
    with torch.no_grad():
        D = TorchDistances.from_collision_set(cs)(kin.poses(torch.as_tensor(X))).numpy()
    seen = set()
    for k, pair in enumerate(cs.pairs):
        shapes = {cs.bodies[pair.first].shape, cs.bodies[pair.second].shape}
        if shapes == {"mesh"}:  # bounding capsules: low by their slack (at most 12 cm here)
            key, low, high = "mesh-mesh", -0.15, 1e-6
        elif "mesh" in shapes:
            key, low, high = "mesh-primitive", -1e-5, 0.03
        elif shapes <= {"capsule", "sphere"}:
            key, low, high = "round-round", -1e-6, 1e-6
        elif shapes & {"capsule", "sphere"}:
            key, low, high = "round-solid", -1e-5, 2e-3
        else:  # the gripper's cylinder against a box: points on its rims
            key, low, high = "solid-solid", -1e-5, 6e-3
        seen.add(key)
        d, c = D[free[:, k], k], C[free[:, k], k]
        assert np.all(d - c >= low), (cs.names(pair), (d - c).min())
        assert np.all(d - c <= high), (cs.names(pair), (d - c).max())
    assert {"mesh-mesh", "mesh-primitive", "round-round", "round-solid", "solid-solid"} <= seen


def _rotations() -> list[pin.SE3]:
    rng = np.random.default_rng(2)
    Ms = [pin.SE3.Random() for _ in range(100)]
    # near the identity and near half turns, where the formulas switch branches
    for angle in (0.0, 1e-9, 1e-5, 1e-3, 0.5 * np.pi, np.pi - 1e-3, np.pi - 1e-7, np.pi):
        axis = rng.normal(size=3)
        Ms.append(pin.SE3(pin.exp3(angle * axis / np.linalg.norm(axis)), rng.normal(size=3)))
    return Ms


@pytest.mark.parametrize("backend", BACKENDS)
def test_log_maps_equal_pinocchio(backend):
    Ms = _rotations()
    R = np.array([M.rotation for M in Ms])
    p = np.array([M.translation for M in Ms])
    if backend == "casadi":
        Rs, ps = ca.SX.sym("R", 3, 3), ca.SX.sym("p", 3)
        f = ca.Function("log6", [Rs, ps], [log6(Rs, ps)])
        out = np.array([np.array(f(Ri, pi)).ravel() for Ri, pi in zip(R, p, strict=True)])
    else:
        ops = NUMPY if backend == "numpy" else torch_ops()
        arr = (lambda a: a) if backend == "numpy" else torch.as_tensor
        Rc = [[arr(R[:, i, j]) for j in range(3)] for i in range(3)]
        w, theta = log3(Rc, ops)
        lin = log6_linear(w, theta, tuple(arr(p[:, i]) for i in range(3)), ops)
        out = np.stack([np.asarray(v) for v in (*lin, *w)], axis=1)
    for k, M in enumerate(Ms):
        ref = pin.log6(M).vector
        if np.linalg.norm(ref[3:]) > np.pi - 1e-6:  # the axis sign is arbitrary at a half turn
            assert abs(np.linalg.norm(out[k, 3:]) - np.linalg.norm(ref[3:])) < 1e-9
            continue
        assert np.abs(out[k] - ref).max() < 1e-9, (k, out[k] - ref)


def _brute_segment_distance(p1, q1, p2, q2, n=801):
    s = np.linspace(0.0, 1.0, n)
    a = p1 + s[:, None] * (q1 - p1)
    b = p2 + s[:, None] * (q2 - p2)
    return float(np.min(np.linalg.norm(a[:, None] - b[None], axis=-1)))


@pytest.mark.parametrize("backend", ["numpy", "torch"])
def test_segment_distance_matches_brute_force(backend):
    rng = np.random.default_rng(0)
    P = rng.normal(size=(25, 4, 3))
    P[0, 1] = P[0, 0]  # a point and a segment
    P[1, 3] = P[1, 2]
    P[2, 2:] = P[2, :2] + np.array([0.0, 0.0, 1.0])  # parallel segments
    comps = [tuple(P[:, k, i] for i in range(3)) for k in range(4)]
    if backend == "numpy":
        d = segment_distance(*comps, NUMPY)
    else:
        d = segment_distance(*[tuple(map(torch.as_tensor, c)) for c in comps], torch_ops()).numpy()
    for k in range(len(P)):
        assert -1e-6 <= _brute_segment_distance(*P[k]) - d[k] < 1e-2


@pytest.mark.parametrize("shape", ["box", "sphere", "cylinder", "capsule"])
def test_signed_distances_equal_coal(shape):
    """Outside: coal's distance from a tiny sphere at the point; inside: the depth along the
    nearest face, known in closed form for points on the shape's axes."""
    import coal

    size = {"box": (0.1, 0.2, 0.3), "sphere": (0.15, 0.0, 0.0)}.get(shape, (0.1, 0.25, 0.0))
    geom = {
        "box": coal.Box(*(2 * np.array(size))),
        "sphere": coal.Sphere(size[0]),
        "cylinder": coal.Cylinder(size[0], 2 * size[1]),
        "capsule": coal.Capsule(size[0], 2 * size[1]),
    }[shape]
    rng = np.random.default_rng(4)
    pts = rng.uniform(-0.6, 0.6, (200, 3))
    d = signed_distance(shape, tuple(pts.T), size, NUMPY)
    probe = coal.Sphere(1e-9)
    for q, dq in zip(pts, d, strict=True):
        if dq <= 1e-3:
            continue
        req, res = coal.DistanceRequest(), coal.DistanceResult()
        ref = coal.distance(
            geom, coal.Transform3s(), probe, coal.Transform3s(np.eye(3), q), req, res
        )
        assert abs(dq - ref) < 1e-6, (q, dq, ref)
    centre = signed_distance(shape, (np.zeros(1),) * 3, size, NUMPY)[0]
    assert centre == pytest.approx(
        -min(s for s in size if s > 0) if shape != "capsule" else -size[0]
    )


def test_bounding_capsules_contain_every_mesh_vertex(supine):
    """Each UR5 mesh's capsules contain its surface points (and so its vertices)."""
    for body in supine.model.collision_set.bodies:
        if body.shape != "mesh":
            continue
        pts = body.points
        inside = np.zeros(len(pts), dtype=bool)
        for a, b, r in body.capsules:
            comps = [tuple(np.broadcast_to(v, pts.shape)[:, i] for i in range(3)) for v in (a, b)]
            dist = segment_distance(*comps, tuple(pts.T), tuple(pts.T), NUMPY)
            inside |= dist <= r + 1e-12
        assert inside.all(), body.name
