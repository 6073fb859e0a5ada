"""Dataset of coupled states labelled by the analytical checker, with continuous residuals.

Sources (the paper's Table I): ``projected`` positives (successful projections that pass every
validity test), and three kinds of negatives: ``failed_projection`` (projections that did not
converge or ended invalid), ``hard_negative`` (perturbations of projected positives that are
invalid: half off the manifold, half moved along it into collision or out of range), and
``uniform`` (uniform robot-human samples). Every label is `toolkit.ValidityChecker.is_valid` of
the stored state, and each state also stores its contact residual, minimum collision distance and
range-of-motion margin; the labels of a chunk are computed in one batch
(`toolkit.batched_validity.BatchedValidity`, which gives the same answers).

Positives come half from the paper's sampler (uniform robot angles, the arm at rest, then the
``handshake`` projector) and half from ours (uniform arm angles, then the ``analytic`` projector on
a random robot branch); the array ``projector`` says which.
"""

from __future__ import annotations

import hashlib
import io
import json
import math
import multiprocessing as mp
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from toolkit import CoupledSystem, DatasetError, Scene, load_scene
from toolkit.batched_validity import BatchedValidity
from toolkit.file_kind import HEAD_BYTES, ZIP_ARCHIVE, file_kind
from toolkit.projectors.base import FAILURE_REASONS

SOURCES: tuple[str, ...] = ("projected", "failed_projection", "hard_negative", "uniform")
# projection attempt statistics per projector: attempts, converged but invalid, failures by reason
STAT_KEYS: tuple[str, ...] = ("attempts", "state_invalid", *FAILURE_REASONS)
ARRAYS: tuple[str, ...] = (
    "x",
    "valid",
    "source",
    "projector",
    "residual_pos_m",
    "residual_rot_rad",
    "min_distance_m",
    "rom_margin_rad",
)


@dataclass(frozen=True)
class DatasetConfig:
    """What to generate.

    Attributes:
        positives: Number of projected positives.
        negatives: Number of negatives, split by the fractions below (rest: uniform).
        failed_fraction: Share of negatives that are failed projections.
        hard_fraction: Share of negatives that are hard perturbations.
        hard_sigma_rad: Largest standard deviation of the perturbations [rad] (each draws one
            uniformly in [0.1, 1] times this).
        chunk_size: Positives per work chunk (the unit of parallel work and of seeding).
        workers: Processes (1 runs in this process).
    """

    positives: int = 5000
    negatives: int = 25000
    failed_fraction: float = 0.2
    hard_fraction: float = 0.4
    hard_sigma_rad: float = 0.1
    chunk_size: int = 250
    workers: int = 2

    def __post_init__(self) -> None:
        if self.positives < 1 or self.negatives < 0 or self.chunk_size < 1 or self.workers < 1:
            raise ValueError("positives and chunk_size must be >= 1, negatives >= 0, workers >= 1")
        if not (
            self.failed_fraction >= 0
            and self.hard_fraction >= 0
            and self.failed_fraction + self.hard_fraction <= 1
        ):
            raise ValueError("failed_fraction + hard_fraction must lie in [0, 1]")


@dataclass
class Dataset:
    """Arrays of one dataset (N samples) and where they came from."""

    x: np.ndarray  # (N, 10) [rad]
    valid: np.ndarray  # (N,) bool
    source: np.ndarray  # (N,) str, one of SOURCES
    projector: np.ndarray  # (N,) str: projector of the sample ("" if none)
    residual_pos_m: np.ndarray  # (N,) contact position error [m]
    residual_rot_rad: np.ndarray  # (N,) contact orientation error [rad]
    min_distance_m: np.ndarray  # (N,) smallest signed distance over the collision pairs [m]
    rom_margin_rad: np.ndarray  # (N,) smallest distance of an arm joint to its range [rad]
    scene: str
    seed: int
    x_lower: np.ndarray  # (10,) joint bounds used for normalisation [rad]
    x_upper: np.ndarray
    stats: dict[str, Any] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.x)

    def residual_targets(self) -> np.ndarray:
        """The residual predictor's targets (N, 4) in the units of `learn.RESIDUAL_TARGETS`."""
        return np.stack(
            [
                np.log10(self.residual_pos_m + 1e-9),
                np.log10(self.residual_rot_rad + 1e-9),
                np.clip(self.min_distance_m, -0.5, 0.5),
                self.rom_margin_rad,
            ],
            axis=1,
        )

    def digest(self) -> str:
        """SHA-256 of the states and labels (identifies the data a checkpoint was trained on)."""
        h = hashlib.sha256()
        h.update(np.ascontiguousarray(self.x, dtype=np.float64).tobytes())
        h.update(np.ascontiguousarray(self.valid, dtype=bool).tobytes())
        return h.hexdigest()

    def to_bytes(self) -> bytes:
        """The dataset as the bytes of a compressed ``.npz`` file (what `save` writes)."""
        buf = io.BytesIO()
        np.savez_compressed(
            buf,
            **{k: getattr(self, k) for k in ARRAYS},
            scene=np.array(self.scene),
            seed=np.array(self.seed),
            x_lower=self.x_lower,
            x_upper=self.x_upper,
            stats=np.array(json.dumps(self.stats)),
        )
        return buf.getvalue()

    @staticmethod
    def file_path(path: str | Path) -> Path:
        """Where `save` writes ``path``: with ``.npz`` appended unless it already ends so."""
        path = Path(path)
        return path if path.suffix == ".npz" else path.with_name(path.name + ".npz")

    def save(self, path: str | Path) -> Path:
        """Write the dataset to `file_path` ``(path)`` and return that path (the command line
        writes `to_bytes` atomically instead)."""
        path = self.file_path(path)
        path.write_bytes(self.to_bytes())
        return path

    @staticmethod
    def load(path: str | Path) -> Dataset:
        """Load and check a dataset file.

        Raises:
            DatasetError: naming the file, when it is missing, not a ``.npz`` archive (saying
                what it is instead), damaged or truncated, or without the expected arrays.
        """
        path = str(path)
        expected = "expected a .npz dataset written by m4c dataset"
        try:
            with open(path, "rb") as f:
                head = f.read(HEAD_BYTES)
        except FileNotFoundError as exc:
            raise DatasetError("no such file", path) from exc
        except IsADirectoryError as exc:
            raise DatasetError(f"is a directory; {expected}", path) from exc
        except OSError as exc:
            raise DatasetError(f"cannot read: {exc.strerror or exc}", path) from exc
        kind = file_kind(head)
        if kind != ZIP_ARCHIVE:
            raise DatasetError(f"not a dataset: it is {kind}; {expected}", path)
        try:
            with np.load(path, allow_pickle=False) as f:
                data = {k: f[k] for k in f.files}
        except Exception as exc:  # numpy and zipfile raise many types for damaged archives
            if isinstance(exc, ValueError) and "pickle" in str(exc):  # an object array
                what = "not a dataset: it holds Python objects, which a dataset never does"
            else:
                what = f"damaged or truncated .npz archive ({type(exc).__name__})"
            raise DatasetError(f"{what}; {expected}", path) from exc
        missing = [k for k in (*ARRAYS, "scene", "seed", "x_lower", "x_upper") if k not in data]
        if missing:
            raise DatasetError(f"not a dataset: missing arrays {missing}; {expected}", path)
        try:
            n = len(data["x"])
            if data["x"].ndim != 2 or data["x"].shape[1] != 10:
                raise DatasetError(f"x has shape {data['x'].shape}, expected (N, 10)", path)
            for k in ARRAYS:
                if len(data[k]) != n:
                    raise DatasetError(f"{k} has {len(data[k])} rows, x has {n}", path)
            if not np.all(np.isfinite(data["x"])):
                raise DatasetError("x holds NaN or infinite values", path)
            stats = json.loads(str(data["stats"])) if "stats" in data else {}
            return Dataset(
                x=data["x"].astype(float),
                valid=data["valid"].astype(bool),
                source=data["source"].astype(str),
                projector=data["projector"].astype(str),
                residual_pos_m=data["residual_pos_m"],
                residual_rot_rad=data["residual_rot_rad"],
                min_distance_m=data["min_distance_m"],
                rom_margin_rad=data["rom_margin_rad"],
                scene=str(data["scene"]),
                seed=int(data["seed"]),
                x_lower=data["x_lower"],
                x_upper=data["x_upper"],
                stats=stats,
            )
        except (TypeError, ValueError) as exc:  # arrays of the wrong kind or shape
            raise DatasetError(
                f"not a dataset: its arrays are of the wrong kind ({exc})", path
            ) from exc

    @staticmethod
    def concatenate(parts: list[Dataset]) -> Dataset:
        """One dataset of several (e.g. both scenes); bounds must agree."""
        if not parts:
            raise DatasetError("no datasets to concatenate")
        for p in parts[1:]:
            if not (
                np.allclose(p.x_lower, parts[0].x_lower)
                and np.allclose(p.x_upper, parts[0].x_upper)
            ):
                raise DatasetError("datasets have different joint bounds")
        cat = {k: np.concatenate([getattr(p, k) for p in parts]) for k in ARRAYS}
        return Dataset(
            **cat,
            scene="+".join(dict.fromkeys(p.scene for p in parts)),  # one scene: its name
            seed=parts[0].seed,
            x_lower=parts[0].x_lower,
            x_upper=parts[0].x_upper,
            stats={
                p.scene
                if [q.scene for q in parts].count(p.scene) == 1
                else f"{p.scene}#{i}": p.stats
                for i, p in enumerate(parts)
            },
        )


@dataclass(frozen=True)
class _Chunk:
    index: int
    positives: int
    failed: int
    hard: int
    uniform: int
    seed: np.random.SeedSequence
    hard_sigma_rad: float


_worker: tuple[CoupledSystem, BatchedValidity] | None = None


def _run_scene_chunk(scene: Scene, chunk: _Chunk) -> dict[str, Any]:
    """A chunk on a worker of an executor: the scene's system is built once per process."""
    global _worker
    if _worker is None or _worker[0].scene != scene:
        system = CoupledSystem(scene)
        _worker = (system, BatchedValidity(system))
    return _run_chunk(chunk, _worker)


def _init_worker(worker: tuple[CoupledSystem, BatchedValidity]) -> None:
    """Hand a forked worker the parent's system and batched test (inherited, not pickled)."""
    global _worker
    _worker = worker


def label_states(
    system: CoupledSystem, xs: np.ndarray, batched: BatchedValidity | None = None
) -> dict[str, np.ndarray]:
    """The analytical label and continuous labels of states ``xs`` (N, 10), keyed by the
    `Dataset` field they fill (``rom_margin_rad``: smallest distance of an arm joint to the edge
    of its range, negative outside). ``batched``: the system's `BatchedValidity`, if built."""
    xs = np.asarray(xs, dtype=float).reshape(-1, 10)
    batched = BatchedValidity(system) if batched is None else batched
    errors = [system.constraint.error(x) for x in xs]
    lo, hi = system.model.x_lower[6:], system.model.x_upper[6:]
    return {
        "valid": batched.check(xs).valid,
        "residual_pos_m": np.array([e.pos_m for e in errors], dtype=float),
        "residual_rot_rad": np.array([e.rot_rad for e in errors], dtype=float),
        "min_distance_m": batched.min_distance(xs),
        "rom_margin_rad": np.minimum(xs[:, 6:] - lo, hi - xs[:, 6:]).min(axis=1),
    }


def _run_chunk(
    chunk: _Chunk, worker: tuple[CoupledSystem, BatchedValidity] | None = None
) -> dict[str, Any]:
    worker = worker if worker is not None else _worker
    assert worker is not None
    system, batched = worker
    rng = np.random.default_rng(chunk.seed)
    m = system.model
    rest = system.rest_state()
    handshake = system.projector("handshake")
    analytic = system.projector("analytic")
    rows: list[tuple[np.ndarray, str, str]] = []
    positives: list[np.ndarray] = []
    stats = {p: dict.fromkeys(STAT_KEYS, 0) for p in ("handshake", "analytic")}
    failed = 0
    while len(positives) < chunk.positives:
        name = "handshake" if len(positives) % 2 == 0 else "analytic"
        x = rest.copy()
        if name == "handshake":
            x[:6] = rng.uniform(m.x_lower[:6], m.x_upper[:6])
            r = handshake.project(x)
        else:
            x[:6] = rng.uniform(-np.pi, np.pi, 6)  # a random robot seed picks a random branch
            x[6:] = rng.uniform(m.x_lower[6:], m.x_upper[6:])
            r = analytic.project(x)
        st = stats[name]
        st["attempts"] += 1
        if not r.success:
            # the analytic projector cannot fail to converge: it fails when the robot cannot
            # reach the arm's grasp (``unreachable``) or only outside its limits
            st[r.reason] += 1
        elif system.validity.is_valid(r.x):
            positives.append(r.x)
            rows.append((r.x, "projected", name))
            continue
        else:
            st["state_invalid"] += 1
        if failed < chunk.failed:
            failed += 1
            rows.append((r.x, "failed_projection", name))
    hard = 0
    while hard < chunk.hard:
        base = positives[int(rng.integers(len(positives)))]
        sigma = rng.uniform(0.1, 1.0) * chunk.hard_sigma_rad
        x = base.copy()
        if hard % 2 == 0:  # off the manifold
            x += rng.normal(0.0, sigma, 10)
        else:  # along the manifold: move the arm, re-solve the robot near the base
            x[6:] += rng.normal(0.0, sigma * 3.0, 4)
            x = analytic.project(x).x
        x = np.clip(x, m.x_lower, m.x_upper)
        if not system.validity.is_valid(x):
            rows.append((x, "hard_negative", "analytic" if hard % 2 else ""))
            hard += 1
    for _ in range(chunk.uniform):
        rows.append((rng.uniform(m.x_lower, m.x_upper), "uniform", ""))
    xs = np.array([r[0] for r in rows])
    return {
        "index": chunk.index,
        "x": xs,
        "source": np.array([r[1] for r in rows]),
        "projector": np.array([r[2] for r in rows]),
        **label_states(system, xs, batched),
        "stats": stats,
    }


def _split(total: int, parts: int) -> list[int]:
    base, extra = divmod(total, parts)
    return [base + (1 if i < extra else 0) for i in range(parts)]


def generate_dataset(
    scene: Scene | str,
    config: DatasetConfig,
    seed: int,
    progress: bool = True,
    map_fn: Callable[[Callable[[Any], Any], list[Any]], list[Any]] | None = None,
) -> Dataset:
    """Generate a dataset; reproducible for a seed whatever the number of workers.

    ``map_fn(fn, chunks)``: run the chunks on a pool of your own (e.g. the Ray trial pool of
    `eval.experiments.trial_pool`; each worker builds the scene's system once); by default,
    ``config.workers`` forked processes that inherit the parent's system. Same seed, same dataset
    either way.
    """
    scene = scene if isinstance(scene, Scene) else load_scene(scene)
    n_chunks = math.ceil(config.positives / config.chunk_size)
    n_failed = round(config.negatives * config.failed_fraction)
    n_hard = round(config.negatives * config.hard_fraction)
    n_uniform = config.negatives - n_failed - n_hard
    seeds = np.random.SeedSequence(seed).spawn(n_chunks)
    chunks = [
        _Chunk(i, p, f, h, u, s, config.hard_sigma_rad)
        for i, (p, f, h, u, s) in enumerate(
            zip(
                _split(config.positives, n_chunks),
                _split(n_failed, n_chunks),
                _split(n_hard, n_chunks),
                _split(n_uniform, n_chunks),
                seeds,
                strict=True,
            )
        )
    ]
    total = config.positives + config.negatives
    bar = tqdm(total=total, desc=f"dataset {scene.name}", unit="state", disable=not progress)
    system = CoupledSystem(scene)
    worker = (system, BatchedValidity(system))
    results = []
    if map_fn is not None:
        results = list(map_fn(partial(_run_scene_chunk, scene), chunks))
        bar.update(total)
    elif config.workers == 1:
        for c in chunks:
            results.append(_run_chunk(c, worker))
            bar.update(len(results[-1]["x"]))
    else:
        ctx = mp.get_context("fork")
        with ctx.Pool(config.workers, initializer=_init_worker, initargs=(worker,)) as pool:
            for res in pool.imap(_run_chunk, chunks):
                results.append(res)
                bar.update(len(res["x"]))
    bar.close()
    results.sort(key=lambda r: r["index"])
    stats: dict[str, Any] = {
        p: {k: sum(r["stats"][p][k] for r in results) for k in STAT_KEYS}
        for p in ("handshake", "analytic")
    }
    stats["config"] = asdict(config)
    return Dataset(
        **{k: np.concatenate([r[k] for r in results]) for k in ARRAYS},
        scene=scene.name,
        seed=seed,
        x_lower=system.model.x_lower.copy(),
        x_upper=system.model.x_upper.copy(),
        stats=stats,
    )
