"""Sweep results on disk: per-object npz files, per-grasp JSONL/CSV, error records.

Layout of a results folder ``DIR``::

    objects/<object_id>.npz   one object's grasps, every field of the output schema (below)
    errors/<object_id>.json   one object that could not be done (deleted once it succeeds)
    grasps.jsonl, grasps.csv  one row per grasp of every object, regenerated from objects/
    errors.jsonl              one line per file in errors/, regenerated
    summary.json, summary.csv the Grasp'D-style table (graspd_jax.evaluate.summary), regenerated
    run.json                  settings, versions, devices and command line of the last run

    claims/<object_id>.lock   which process is working on an object (graspd_jax.claims)

Every file is written atomically (temporary file in the same folder, then ``os.replace``), so a
reader never sees half a file and a killed run leaves only complete files (and at worst a
stale ``.*.<host>.<pid>.*.tmp`` that :func:`remove_stale_temporaries` deletes once its writer
is gone). Written files get the mode ``open`` would give them (0666 minus the umask).

An object is *done* iff its npz opens, has every required field, holds the object its name
says (``object_id`` equals the file name: a copy under another name is ignored), and was made
from the same mesh content (``mesh_sha256``), at the same requested size, with the same
settings (``fingerprint``) and the same package versions (``versions_json``); see
:func:`record_matches`.

Per-object npz fields (n grasps, J joints; the same names are used in JSONL/CSV rows):
  object_id, object_path, object_sha256 (file bytes + scale), mesh_sha256 (file bytes only),
  object_size (the requested bounding-box diagonal of --size, m; NaN without --size),
  object_scale, object_offset (3,)
  (input frame = internal + offset), object_watertight, seed (the PRNG seed of this object),
  sweep_seed, grasp (n,) index, wrist_pos (n,3) m in the input mesh frame, wrist_quat (n,4)
  wxyz, joints / pregrasp_joints / squeeze_joints (n,J) rad, joint_names (J,), loss (n,),
  loss_<term> (n,) per loss term, loss_terms (names), valid (n,), every metric of
  ``graspd_jax.evaluate.METRIC_FIELDS`` (n,), hand_path, hand_sha256, config_json (optimiser
  and evaluation settings), thresholds_json (the evaluation's thresholds), fingerprint (hash of
  the settings that determine results), versions_json (versions of the packages that made it),
  optimize_s, evaluate_s, schema_version; written by the sweep also ``written_by``
  ("<host>:<pid>" of the process that wrote it; optional);
  sim_displacement_cm_per_direction (n, 6) when simulated (optional);
  feature_<name> (n,) per predicted-success feature the score is made of (``Grasps.features``:
  escape_margin, ..., and closing_drift_cm, closing_rotation_deg, closing_fingertips,
  closing_factor when the candidates were screened), feature_names (names) (optional).
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import socket
import tempfile
import time
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from graspd_jax.evaluate.config import BOOL_METRIC_FIELDS, METRIC_FIELDS

SCHEMA_VERSION = 3
OBJECTS_DIR = "objects"
DIRECTION_FIELD = "sim_displacement_cm_per_direction"
"""Optional (n, 6) array: displacement per pull direction (when simulated)."""
ERRORS_DIR = "errors"
TMP_SUFFIX = ".tmp"
_UMASK = os.umask(0o022)
os.umask(_UMASK)
_FILE_MODE = 0o666 & ~_UMASK
"""Mode of written files (as ``open`` would create them; mkstemp's are private)."""

PER_GRASP_ARRAYS = ("wrist_pos", "wrist_quat", "joints", "pregrasp_wrist_pos",
                    "pregrasp_wrist_quat", "pregrasp_joints", "squeeze_joints", "loss", "valid",
                    "score") + METRIC_FIELDS
"""Fields with one entry per grasp (leading axis n), besides ``grasp`` and ``loss_<term>``."""
SCALARS = ("object_id", "object_path", "object_sha256", "mesh_sha256", "object_size",
           "object_scale", "object_watertight", "seed", "sweep_seed", "hand_path", "hand_sha256",
           "config_json", "thresholds_json", "fingerprint", "versions_json", "optimize_s",
           "evaluate_s", "schema_version")
_STRING_SCALARS = ("object_id", "object_path", "object_sha256", "mesh_sha256", "hand_path",
                   "hand_sha256", "config_json", "thresholds_json", "fingerprint",
                   "versions_json")
RECORD_FIELDS = ("object_id", "object_path", "mesh_sha256", "object_size", "fingerprint",
                 "versions_json", "config_json", "schema_version")
"""The few scalars :func:`read_record` reads to decide whether an object is done."""
STALE_TMP_AGE_S = 3600.0
"""A temporary whose writer cannot be checked (another host) is deleted after this long."""
HOST = socket.gethostname()
REQUIRED = SCALARS + PER_GRASP_ARRAYS + ("grasp", "joint_names", "loss_terms", "object_offset")
_STRING_COLUMNS = ("object_id", "object_path", "hand_path", "hand_sha256", "object", "path")


# ----------------------------------------------------------------------------- atomic writes


def atomic_write(path: Path, write) -> None:
    """Calls ``write(binary file)`` on a temporary file next to ``path``, then renames it."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.{HOST}.{os.getpid()}.",
                               suffix=TMP_SUFFIX)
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
    atomic_write(Path(path), lambda f: f.write(data))


def write_text(path: str | os.PathLike, text: str) -> None:
    """Writes UTF-8 ``text`` to ``path`` atomically."""
    write_bytes(path, text.encode("utf-8"))


def write_json(path: str | os.PathLike, obj) -> None:
    """Writes ``obj`` as indented JSON atomically (non-finite floats as null / "inf")."""
    write_text(path, json.dumps(json_safe(obj), indent=1, allow_nan=False) + "\n")


def write_npz(path: str | os.PathLike, arrays: Mapping[str, np.ndarray]) -> None:
    """Writes an (uncompressed) npz atomically; every array must load without pickle."""
    atomic_write(Path(path), lambda f: np.savez(f, **arrays))


def pid_alive(pid: int) -> bool:
    """Whether process ``pid`` of this host is running (a zombie counts as dead)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except (OSError, IndexError):
        return True


def _writer_gone(name: str, age_s: float) -> bool:
    """Whether the writer of temporary ``.<target>.<host>.<pid>.<random>.tmp`` is gone: a dead
    pid of this host; otherwise (another host, or a name without host and pid) when it is
    older than ``STALE_TMP_AGE_S``."""
    mine = f".{HOST}."
    if mine in name:
        pid = name.split(mine, 1)[1].split(".", 1)[0]
        if pid.isdigit():
            return not pid_alive(int(pid))
    return age_s > STALE_TMP_AGE_S


def remove_stale_temporaries(folder: str | os.PathLike) -> int:
    """Deletes temporaries a killed writer left in ``folder`` (not recursive); those of live
    writers (another sweep process sharing the folder) are kept. Returns the count."""
    folder = Path(folder)
    if not folder.is_dir():
        return 0
    count = 0
    now = time.time()
    for p in folder.iterdir():
        if not (p.name.startswith(".") and p.name.endswith(TMP_SUFFIX)):
            continue
        try:
            st = p.stat()
        except OSError:
            continue
        if p.is_file() and _writer_gone(p.name, now - st.st_mtime):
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
    def feature_names(self) -> tuple[str, ...]:
        """The predicted-success features stored (none in files written before them)."""
        return tuple(str(t) for t in self.arrays.get("feature_names", ()))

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
                if name == "score":
                    for f in self.feature_names:
                        row[f"feature_{f}"] = a[f"feature_{f}"][i].item()
            row["joint_names"] = [str(n) for n in a["joint_names"]]
            row.update(object_path=str(a["object_path"]), object_scale=float(a["object_scale"]),
                       hand_path=str(a["hand_path"]), hand_sha256=str(a["hand_sha256"]))
            out.append(row)
        return out


def metrics_from_result(result: ObjectResult):
    """The ``graspd_jax.evaluate.Metrics`` stored in an :class:`ObjectResult`: its
    ``METRIC_FIELDS`` and thresholds (what the summary table is built from)."""
    from graspd_jax.evaluate import Metrics

    return Metrics(**{f: np.asarray(result[f]) for f in METRIC_FIELDS},
                   thresholds=result.thresholds)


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
    versions: dict,
    mesh_sha256: str,
    size: float | None,
    optimize_s: float,
    evaluate_s: float,
) -> dict[str, np.ndarray]:
    """The npz arrays of one object.

    Args:
      object_id: the object's id in the sweep.
      mesh: its ``graspd_jax.objects.Mesh``.
      grasps: ``graspd_jax.optim.optimizer.Grasps`` (input mesh frame), n grasps.
      metrics: ``graspd_jax.evaluate.Metrics`` of those grasps.
      seed: the PRNG seed the grasps were optimised with. sweep_seed: the sweep's ``--seed``.
      hand_path, hand_sha256: the hand MJCF and its hash.
      config: JSON-ready settings (optimiser and evaluation).
      fingerprint: hash of the settings that determine the results.
      versions: package name -> version of the packages the results depend on.
      mesh_sha256: sha256 of the mesh file's bytes.
      size: the requested bounding-box diagonal (m), None when the mesh was only scaled.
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
        "mesh_sha256": np.asarray(mesh_sha256),
        "object_size": np.asarray(np.nan if size is None else float(size)),
        "object_scale": np.asarray(float(mesh.scale)),
        "object_offset": np.asarray(mesh.offset, np.float64),
        "object_watertight": np.asarray(bool(mesh.watertight)),
        "seed": np.asarray(int(seed)),
        "sweep_seed": np.asarray(int(sweep_seed)),
        "grasp": np.arange(n, dtype=np.int64),
        "wrist_pos": np.asarray(grasps.wrist_pos, np.float64),
        "wrist_quat": np.asarray(grasps.wrist_quat, np.float64),
        "joints": np.asarray(grasps.joints, np.float64),
        "pregrasp_wrist_pos": np.asarray(grasps.pregrasp_wrist_pos, np.float64),
        "pregrasp_wrist_quat": np.asarray(grasps.pregrasp_wrist_quat, np.float64),
        "pregrasp_joints": np.asarray(grasps.pregrasp_joints, np.float64),
        "squeeze_joints": np.asarray(grasps.squeeze_joints, np.float64),
        "score": np.asarray(grasps.score, np.float64),
        "joint_names": np.asarray(list(grasps.joint_names), dtype=str),
        "loss": np.asarray(grasps.loss, np.float64),
        "loss_terms": np.asarray(list(terms), dtype=str).reshape(len(terms)),
        "valid": np.asarray(grasps.valid, bool),
        "hand_path": np.asarray(str(hand_path)),
        "hand_sha256": np.asarray(hand_sha256),
        "config_json": np.asarray(json.dumps(json_safe(config), sort_keys=True)),
        "thresholds_json": np.asarray(json.dumps(json_safe(metrics.thresholds), sort_keys=True)),
        "fingerprint": np.asarray(fingerprint),
        "versions_json": np.asarray(json.dumps(json_safe(versions), sort_keys=True)),
        "optimize_s": np.asarray(float(optimize_s)),
        "evaluate_s": np.asarray(float(evaluate_s)),
    }
    for t in terms:
        arrays[f"loss_{t}"] = np.asarray(grasps.terms[t], np.float64)
    features = dict(getattr(grasps, "features", None) or {})
    names = sorted(features)
    arrays["feature_names"] = np.asarray(names, dtype=str).reshape(len(names))
    for name in names:
        arrays[f"feature_{name}"] = np.asarray(features[name], np.float64).reshape(n)
    for f in METRIC_FIELDS:
        dtype = bool if f in BOOL_METRIC_FIELDS else np.float64
        arrays[f] = np.asarray(getattr(metrics, f), dtype)
    per_direction = getattr(metrics, DIRECTION_FIELD, None)
    if per_direction is not None:  # (n, 6): the report plots which pull drops the object
        arrays[DIRECTION_FIELD] = np.asarray(per_direction, np.float64).reshape(n, -1)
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
    for k in _STRING_SCALARS + ("written_by",):
        if k in arrays:
            arrays[k] = str(arrays[k])
    for k in ("object_scale", "object_size", "optimize_s", "evaluate_s"):
        arrays[k] = float(arrays[k])
    for k in ("seed", "sweep_seed", "schema_version"):
        arrays[k] = int(arrays[k])
    if not math.isfinite(arrays["object_size"]):
        arrays["object_size"] = None
    arrays["object_watertight"] = bool(arrays["object_watertight"])
    n = arrays["loss"].shape[0]
    terms = [f"loss_{t}" for t in arrays["loss_terms"]]
    terms += [f"feature_{t}" for t in arrays.get("feature_names", ())]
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


def read_record(path: str | os.PathLike) -> dict | None:
    """The :data:`RECORD_FIELDS` of one npz (read lazily: not the per-grasp arrays), as Python
    values, or None when the file does not open or lacks one of them."""
    try:
        with np.load(path, allow_pickle=False) as z:
            if any(k not in z.files for k in RECORD_FIELDS):
                return None
            rec = {k: z[k].item() for k in RECORD_FIELDS}
    except Exception:  # zipfile / numpy raise many types on damaged files
        return None
    rec["object_size"] = None if not math.isfinite(rec["object_size"]) else rec["object_size"]
    return rec


@dataclass(frozen=True)
class Expected:
    """What an object's result must have been made from to count as done.

    Attributes:
      mesh_sha256: sha256 of the mesh file's bytes (None: not checked).
      size: requested bounding-box diagonal, m (None: no --size).
      fingerprint: hash of the settings that determine results.
      versions: package versions, as stored in ``versions_json``.
    """

    mesh_sha256: str | None
    size: float | None
    fingerprint: str
    versions: dict


def record_matches(record: dict | None, object_id: str, expected: Expected) -> bool:
    """Whether a :func:`read_record` result is a finished result of ``object_id`` made from
    ``expected``'s mesh, size, settings and versions."""
    if record is None or record["object_id"] != object_id:
        return False
    return (
        record["fingerprint"] == expected.fingerprint
        and json.loads(record["versions_json"]) == json_safe(expected.versions)
        and (expected.mesh_sha256 is None or record["mesh_sha256"] == expected.mesh_sha256)
        and record["object_size"] == expected.size
    )


def same_run(record: dict | None, fingerprint: str, versions: dict) -> bool:
    """Whether a record was made with these settings and package versions."""
    return (record is not None and record["fingerprint"] == fingerprint
            and json.loads(record["versions_json"]) == json_safe(versions))


def is_done(out: str | os.PathLike, object_id: str, expected: Expected | None = None) -> bool:
    """Whether ``objects/<object_id>.npz`` is a complete result of that object (and, when
    ``expected`` is given, made from that mesh, size, settings and versions)."""
    p = object_path(out, object_id)
    if not p.is_file():
        return False
    if expected is None:
        try:
            return load_object_result(p).object_id == object_id
        except ValueError:
            return False
    return record_matches(read_record(p), object_id, expected)


def iter_records(out: str | os.PathLike) -> Iterable[tuple[Path, dict | None]]:
    """(path, :func:`read_record`) of every ``objects/*.npz``, sorted by file name."""
    folder = Path(out) / OBJECTS_DIR
    if folder.is_dir():
        for p in sorted(folder.glob("*.npz")):
            yield p, read_record(p)


def iter_results(out: str | os.PathLike, fingerprint: str | None = None,
                 versions: dict | None = None,
                 skipped: list[str] | None = None) -> Iterable[ObjectResult]:
    """Every readable ``objects/*.npz`` of a results folder, sorted by file name.

    Args:
      out: the results folder.
      fingerprint, versions: when given, only results made with these settings and versions.
      skipped: when given, one line is appended per file left out, with the reason.

    Unreadable files, and files whose ``object_id`` is not their name (a copy), are left out.
    """
    folder = Path(out) / OBJECTS_DIR
    if not folder.is_dir():
        return
    for p in sorted(folder.glob("*.npz")):
        try:
            r = load_object_result(p)
        except ValueError as e:
            if skipped is not None:
                skipped.append(str(e))
            continue
        if r.object_id != p.stem:
            if skipped is not None:
                skipped.append(f"{p}: holds object {r.object_id!r}, not {p.stem!r} (a copy?)")
            continue
        if fingerprint is not None and not same_run(
                {k: r[k] for k in ("fingerprint", "versions_json")}, fingerprint, versions or {}):
            if skipped is not None:
                skipped.append(f"{p}: made with other settings or package versions")
            continue
        yield r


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
