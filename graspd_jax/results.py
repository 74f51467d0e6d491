"""Sweep results on disk: per-object npz files, per-grasp JSONL/CSV, error records.

Layout of a results folder ``DIR``::

    objects/<object_id>.npz   one object's grasps, every field of the output schema (below)
    errors/<object_id>.json   one object that could not be done (deleted once it succeeds)
    grasps.jsonl, grasps.csv  one row per grasp of every object, regenerated from objects/
    errors.jsonl              one line per file in errors/, regenerated
    summary.json, summary.csv the 001-style table (graspd_jax.evaluate.summary), regenerated
    run.json                  settings, versions, devices and command line of the last run

Every file is written atomically (temporary file in the same folder, then ``os.replace``), so a
reader never sees half a file and a killed run leaves only complete files (and at worst a
stale ``*.tmp`` that :func:`remove_stale_temporaries` deletes). An object is *done* iff its npz
opens, has every required field and was made with the same settings (``fingerprint``).

Per-object npz fields (n grasps, J joints; the same names are used in JSONL/CSV rows):
  object_id, object_path, object_sha256 (file bytes + scale), object_scale, object_offset (3,)
  (input frame = internal + offset), object_watertight, seed (the PRNG seed of this object),
  sweep_seed, grasp (n,) index, wrist_pos (n,3) m in the input mesh frame, wrist_quat (n,4)
  wxyz, joints / pregrasp_joints / squeeze_joints (n,J) rad, joint_names (J,), loss (n,),
  loss_<term> (n,) per loss term, loss_terms (names), valid (n,), every metric of
  ``graspd_jax.evaluate.METRIC_FIELDS`` (n,), hand_path, hand_sha256, config_json (optimiser
  and evaluation settings), thresholds_json (the evaluation's thresholds), fingerprint,
  optimize_s, evaluate_s, schema_version.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import tempfile
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from graspd_jax.evaluate.config import BOOL_METRIC_FIELDS, METRIC_FIELDS

SCHEMA_VERSION = 1
OBJECTS_DIR = "objects"
ERRORS_DIR = "errors"
TMP_SUFFIX = ".tmp"
_UMASK = os.umask(0o022)
os.umask(_UMASK)
_FILE_MODE = 0o666 & ~_UMASK
"""Mode of written files (as ``open`` would create them; mkstemp's are private)."""

PER_GRASP_ARRAYS = ("wrist_pos", "wrist_quat", "joints", "pregrasp_joints", "squeeze_joints",
                    "loss", "valid") + METRIC_FIELDS
"""Fields with one entry per grasp (leading axis n), besides ``grasp`` and ``loss_<term>``."""
SCALARS = ("object_id", "object_path", "object_sha256", "object_scale", "object_watertight",
           "seed", "sweep_seed", "hand_path", "hand_sha256", "config_json", "thresholds_json",
           "fingerprint", "optimize_s", "evaluate_s", "schema_version")
REQUIRED = SCALARS + PER_GRASP_ARRAYS + ("grasp", "joint_names", "loss_terms", "object_offset")
_STRING_COLUMNS = ("object_id", "object_path", "hand_path", "hand_sha256", "object", "path")


# ----------------------------------------------------------------------------- atomic writes


def _atomic(path: Path, write) -> None:
    """Calls ``write(binary file)`` on a temporary file next to ``path``, then renames it."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=TMP_SUFFIX)
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, _FILE_MODE)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """Writes ``data`` to ``path`` atomically."""
    _atomic(Path(path), lambda f: f.write(data))


def write_text(path: str | os.PathLike, text: str) -> None:
    """Writes UTF-8 ``text`` to ``path`` atomically."""
    write_bytes(path, text.encode("utf-8"))


def write_json(path: str | os.PathLike, obj) -> None:
    """Writes ``obj`` as indented JSON atomically (non-finite floats as null / "inf")."""
    write_text(path, json.dumps(json_safe(obj), indent=1, allow_nan=False) + "\n")


def write_npz(path: str | os.PathLike, arrays: Mapping[str, np.ndarray]) -> None:
    """Writes an (uncompressed) npz atomically; every array must load without pickle."""
    _atomic(Path(path), lambda f: np.savez(f, **arrays))


def remove_stale_temporaries(folder: str | os.PathLike) -> int:
    """Deletes temporaries a killed writer left in ``folder`` (not recursive). Returns count."""
    folder = Path(folder)
    if not folder.is_dir():
        return 0
    count = 0
    for p in folder.iterdir():
        if p.name.startswith(".") and p.name.endswith(TMP_SUFFIX) and p.is_file():
            p.unlink(missing_ok=True)
            count += 1
    return count


def json_safe(v):
    """``v`` with numpy types made Python and non-finite floats made JSON-legal
    (NaN → null, ±inf → "inf"/"-inf")."""
    if isinstance(v, dict):
        return {str(k): json_safe(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [json_safe(x) for x in v]
    if isinstance(v, np.ndarray):
        return json_safe(v.tolist())
    if isinstance(v, np.generic):
        v = v.item()
    if isinstance(v, float) and not math.isfinite(v):
        return None if math.isnan(v) else ("inf" if v > 0 else "-inf")
    return v


# ------------------------------------------------------------------------- object results


@dataclass(frozen=True)
class ObjectResult:
    """The contents of one ``objects/<object_id>.npz`` (numpy arrays and Python scalars).

    Attributes:
      arrays: every field listed in the module docstring, by name.
    """

    arrays: dict

    def __getitem__(self, name: str):
        return self.arrays[name]

    def __len__(self) -> int:
        return int(self.arrays["loss"].shape[0])

    @property
    def object_id(self) -> str:
        return str(self.arrays["object_id"])

    @property
    def loss_terms(self) -> tuple[str, ...]:
        return tuple(str(t) for t in self.arrays["loss_terms"])

    @property
    def config(self) -> dict:
        return json.loads(str(self.arrays["config_json"]))

    @property
    def thresholds(self) -> dict:
        return json.loads(str(self.arrays["thresholds_json"]))

    def rows(self) -> list[dict]:
        """One dict per grasp (JSON-ready Python values), names as in the npz."""
        a = self.arrays
        out = []
        for i in range(len(self)):
            row = {"object_id": self.object_id, "grasp": int(a["grasp"][i]),
                   "seed": int(a["seed"])}
            for name in PER_GRASP_ARRAYS:
                v = a[name][i]
                row[name] = v.tolist() if np.ndim(v) else v.item()
                if name == "loss":
                    for t in self.loss_terms:
                        row[f"loss_{t}"] = a[f"loss_{t}"][i].item()
            row["joint_names"] = [str(n) for n in a["joint_names"]]
            row.update(object_path=str(a["object_path"]), object_scale=float(a["object_scale"]),
                       hand_path=str(a["hand_path"]), hand_sha256=str(a["hand_sha256"]))
            out.append(row)
        return out


def pack_object(
    *,
    object_id: str,
    mesh,
    grasps,
    metrics,
    seed: int,
    sweep_seed: int,
    hand_path: str,
    hand_sha256: str,
    config: dict,
    fingerprint: str,
    optimize_s: float,
    evaluate_s: float,
) -> dict[str, np.ndarray]:
    """The npz arrays of one object.

    Args:
      object_id: the object's id in the sweep.
      mesh: its ``graspd_jax.objects.Mesh``.
      grasps: ``graspd_jax.optimizer.Grasps`` (input mesh frame), n grasps.
      metrics: ``graspd_jax.evaluate.Metrics`` of those grasps.
      seed: the PRNG seed the grasps were optimised with. sweep_seed: the sweep's ``--seed``.
      hand_path, hand_sha256: the hand MJCF and its hash.
      config: JSON-ready settings (optimiser and evaluation).
      fingerprint: hash of the settings that determine the results.
      optimize_s, evaluate_s: wall times, s.

    Returns:
      name → array, ready for :func:`write_npz`.
    """
    n = len(grasps.loss)
    terms = tuple(sorted(grasps.terms))
    arrays = {
        "schema_version": np.asarray(SCHEMA_VERSION),
        "object_id": np.asarray(object_id),
        "object_path": np.asarray(str(mesh.path)),
        "object_sha256": np.asarray(mesh.sha256),
        "object_scale": np.asarray(float(mesh.scale)),
        "object_offset": np.asarray(mesh.offset, np.float64),
        "object_watertight": np.asarray(bool(mesh.watertight)),
        "seed": np.asarray(int(seed)),
        "sweep_seed": np.asarray(int(sweep_seed)),
        "grasp": np.arange(n, dtype=np.int64),
        "wrist_pos": np.asarray(grasps.wrist_pos, np.float64),
        "wrist_quat": np.asarray(grasps.wrist_quat, np.float64),
        "joints": np.asarray(grasps.joints, np.float64),
        "pregrasp_joints": np.asarray(grasps.pregrasp_joints, np.float64),
        "squeeze_joints": np.asarray(grasps.squeeze_joints, np.float64),
        "joint_names": np.asarray(list(grasps.joint_names), dtype=str),
        "loss": np.asarray(grasps.loss, np.float64),
        "loss_terms": np.asarray(list(terms), dtype=str).reshape(len(terms)),
        "valid": np.asarray(grasps.valid, bool),
        "hand_path": np.asarray(str(hand_path)),
        "hand_sha256": np.asarray(hand_sha256),
        "config_json": np.asarray(json.dumps(json_safe(config), sort_keys=True)),
        "thresholds_json": np.asarray(json.dumps(json_safe(metrics.thresholds), sort_keys=True)),
        "fingerprint": np.asarray(fingerprint),
        "optimize_s": np.asarray(float(optimize_s)),
        "evaluate_s": np.asarray(float(evaluate_s)),
    }
    for t in terms:
        arrays[f"loss_{t}"] = np.asarray(grasps.terms[t], np.float64)
    for f in METRIC_FIELDS:
        dtype = bool if f in BOOL_METRIC_FIELDS else np.float64
        arrays[f] = np.asarray(getattr(metrics, f), dtype)
    return arrays


def load_object_result(path: str | os.PathLike) -> ObjectResult:
    """Reads one object's npz (no pickle).

    Raises:
      ValueError: the file does not open as an npz, or lacks a required field, or its
        per-grasp fields disagree in length.
    """
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except Exception as e:  # zipfile / numpy raise many types on damaged files
        raise ValueError(f"{path}: unreadable results file: {type(e).__name__}: {e}") from None
    missing = [k for k in REQUIRED if k not in arrays]
    if missing:
        raise ValueError(f"{path}: missing fields {missing}")
    for k in ("object_id", "object_path", "object_sha256", "hand_path", "hand_sha256",
              "config_json", "thresholds_json", "fingerprint"):
        arrays[k] = str(arrays[k])
    for k in ("object_scale", "optimize_s", "evaluate_s"):
        arrays[k] = float(arrays[k])
    for k in ("seed", "sweep_seed", "schema_version"):
        arrays[k] = int(arrays[k])
    arrays["object_watertight"] = bool(arrays["object_watertight"])
    n = arrays["loss"].shape[0]
    terms = [f"loss_{t}" for t in arrays["loss_terms"]]
    bad = [k for k in PER_GRASP_ARRAYS + ("grasp",) + tuple(terms)
           if k not in arrays or arrays[k].shape[:1] != (n,)]
    if bad:
        raise ValueError(f"{path}: fields {bad} do not have {n} grasps")
    return ObjectResult(arrays)


def object_path(out: str | os.PathLike, object_id: str) -> Path:
    """``DIR/objects/<object_id>.npz``."""
    return Path(out) / OBJECTS_DIR / f"{object_id}.npz"


def error_path(out: str | os.PathLike, object_id: str) -> Path:
    """``DIR/errors/<object_id>.json``."""
    return Path(out) / ERRORS_DIR / f"{object_id}.json"


def is_done(out: str | os.PathLike, object_id: str, fingerprint: str | None = None) -> bool:
    """Whether the object's npz exists, loads, and (if given) has this ``fingerprint``."""
    p = object_path(out, object_id)
    if not p.is_file():
        return False
    try:
        r = load_object_result(p)
    except ValueError:
        return False
    return fingerprint is None or r["fingerprint"] == fingerprint


def iter_results(out: str | os.PathLike) -> Iterable[ObjectResult]:
    """Every readable ``objects/*.npz`` of a results folder, sorted by file name.

    Unreadable files are skipped (a sweep rerun redoes them).
    """
    folder = Path(out) / OBJECTS_DIR
    if not folder.is_dir():
        return
    for p in sorted(folder.glob("*.npz")):
        try:
            yield load_object_result(p)
        except ValueError:
            continue


# --------------------------------------------------------------------------------- errors


def write_error(out: str | os.PathLike, record: dict) -> None:
    """Records an object that failed: ``errors/<object_id>.json`` (atomic)."""
    write_json(error_path(out, record["object"]), record)


def clear_error(out: str | os.PathLike, object_id: str) -> None:
    """Forgets an earlier failure of ``object_id`` (it succeeded now)."""
    error_path(out, object_id).unlink(missing_ok=True)


def read_errors(out: str | os.PathLike) -> list[dict]:
    """Every error record in ``errors/``, sorted by object id (unreadable ones skipped)."""
    folder = Path(out) / ERRORS_DIR
    records = []
    if folder.is_dir():
        for p in sorted(folder.glob("*.json")):
            try:
                records.append(json.loads(p.read_text()))
            except (OSError, ValueError):
                continue
    return records


# ------------------------------------------------------------------- per-grasp row files


def to_jsonl(rows: Iterable[dict]) -> str:
    """One JSON object per line (non-finite floats as null / "inf")."""
    return "".join(json.dumps(json_safe(r), allow_nan=False) + "\n" for r in rows)


def to_csv(rows: list[dict]) -> str:
    """CSV with the rows' keys as header (union, in first-seen order); list values are
    JSON-encoded cells (e.g. ``wrist_pos`` is ``"[0.01, 0.02, 0.1]"``), missing values empty."""
    columns: dict[str, None] = {}
    for r in rows:
        columns.update(dict.fromkeys(r))
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(columns), restval="")
    writer.writeheader()
    for r in rows:
        writer.writerow({k: json.dumps(json_safe(v)) if isinstance(v, (list, tuple))
                         else json_safe(v) for k, v in r.items()})
    return buf.getvalue()


def read_jsonl(path: str | os.PathLike) -> list[dict]:
    """Reads a JSONL file written by :func:`to_jsonl`."""
    return [json.loads(line) for line in Path(path).read_text().splitlines() if line.strip()]


def read_csv(path: str | os.PathLike) -> list[dict]:
    """Reads a CSV written by :func:`to_csv`, decoding JSON cells (lists, numbers, booleans)."""
    rows = []
    with open(path, newline="") as f:
        for r in csv.DictReader(f):
            row = {}
            for k, v in r.items():
                if k in _STRING_COLUMNS:
                    row[k] = v
                    continue
                if v == "":
                    row[k] = None
                    continue
                try:
                    row[k] = json.loads(v)
                except ValueError:
                    row[k] = {"True": True, "False": False}.get(v, v)
            rows.append(row)
    return rows
