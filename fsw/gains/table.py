"""The gain table: everything the θ-D law precomputes offline, in one file the flight code boots from.

Per cycle k of the flight grid (t_k = k·dt, k = 0 … N−1; T0 also at t_N = tf):

====================  ===================  ==================================================
array                 shape                meaning
====================  ===================  ==================================================
``t_ns``              (N+1,) int64         grid times, integer nanoseconds
``T0``                (N+1, n, n)          Riccati solution T0(t_k) (seed eq. 2.19)
``lyap_v``            (N, n, n) complex    eigenvectors V of Acl(t_k) = A0 − G0 T0(t_k)
``lyap_w``            (N, n, n) complex    V⁻¹
``lyap_m``            (N, n, n) complex    1/(λ_i + λ_j) (zero on unusable cycles)
``lyap_cond``         (N,)                 condition number of T ↦ T Acl + Aclᵀ T
``lyap_kappa_v``      (N,)                 condition number of V
``usable``            (N,) bool            False: the series terms are disabled on this cycle
``eps``               (N, n_terms−1)       D-term factors ε_n(t_k), n = 1 … n_terms−1
``a0``, ``g0``        (n, n), (n, m)       the constant split
``r_inv``             (m, m)               R⁻¹
``q``, ``s_f``        (n, n)               weights (for the FSDRE law and the cost)
====================  ===================  ==================================================

plus ``meta``: the design inputs (JSON). A table designed for a run flown on the θ-D filter
also holds the filter's table (metadata ``filter``: ``kind = "thetad_filter"``, its ``rows``
R, its state count n′, its design ``inputs``; arrays ``filter_p0`` (R, n′, n′),
``filter_phi0``, ``filter_q_d`` (n′, n′), ``filter_lyap_v|w|m`` (R, n′, n′) complex,
``filter_usable`` (R,); :mod:`fsw.estimation.filter_table`). The file is a NumPy ``.npz``; its content hash (SHA-256
over the metadata and every array's name, dtype, shape and bytes) is stored with it and checked
on load.
"""

from __future__ import annotations

import hashlib
import json
import os
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from fsw.errors import GainTableError

FORMAT_VERSION = 1

ARRAY_NAMES = ("t_ns", "T0", "lyap_v", "lyap_w", "lyap_m", "lyap_cond", "lyap_kappa_v", "usable",
               "eps", "a0", "g0", "r_inv", "q", "s_f")
#: the discrete form's extra arrays, one per interval: the split sampled over the step (plant
#: Φ0, Γ0, cost Q_d, M_d, R_d) and the feed-forward correction Δu_ff; in a discrete table T0
#: holds the discrete Riccati rows P0_k
DISCRETE_ARRAY_NAMES = ("phi0", "gamma0", "q_d", "m_d", "r_d", "du_ff")


#: a θ-D filter table's arrays (metadata ``filter``; :mod:`fsw.estimation.filter_table`): its
#: rows P0⁻_j, the split's transition and process noise over the nominal interval, each row's
#: Stein factors and usability
FILTER_ARRAY_NAMES = ("filter_p0", "filter_phi0", "filter_q_d", "filter_lyap_v",
                      "filter_lyap_w", "filter_lyap_m", "filter_usable")


def array_names(meta: dict[str, Any]) -> tuple[str, ...]:
    """The arrays a table with this metadata holds (and its hash covers)."""
    return (ARRAY_NAMES + (DISCRETE_ARRAY_NAMES if meta.get("form") == "discrete" else ())
            + (FILTER_ARRAY_NAMES if meta.get("filter") else ()))


def _filter_layout(record: Any) -> dict[str, tuple[tuple[int, ...], np.dtype]]:
    """The ``filter_*`` arrays' shapes and dtypes from the metadata's ``filter`` (``rows``,
    ``n``)."""
    if not isinstance(record, dict):
        raise GainTableError(f"metadata 'filter' is {record!r}, expected a table")
    dims = []
    for key in ("rows", "n"):
        value = record.get(key)
        if isinstance(value, bool) or not isinstance(value, int) or not 1 <= value <= 1 << 20:
            raise GainTableError(f"metadata 'filter.{key}' is {value!r}, expected a positive "
                                 f"integer")
        dims.append(value)
    rows, n = dims
    f8, c16 = np.dtype(np.float64), np.dtype(np.complex128)
    return {"filter_p0": ((rows, n, n), f8), "filter_phi0": ((n, n), f8),
            "filter_q_d": ((n, n), f8), "filter_lyap_v": ((rows, n, n), c16),
            "filter_lyap_w": ((rows, n, n), c16), "filter_lyap_m": ((rows, n, n), c16),
            "filter_usable": ((rows,), np.dtype(np.bool_))}


#: Largest table accepted, elements of all its arrays together (J2 at 10 Hz over four orbits,
#: the largest shipped design, is ~5e7): a header beyond it is a crafted or damaged file, not a
#: design, refused before anything is allocated for it.
MAX_TABLE_ELEMENTS = 2_000_000_000


def expected_layout(meta: dict[str, Any]) -> dict[str, tuple[tuple[int, ...], np.dtype]]:
    """Each array's shape and dtype as the metadata implies them (``n``, ``m``, ``n_terms``,
    ``dt_ns``, ``tf_ns``: N = tf/dt rows).

    Raises
    ------
    GainTableError
        When those metadata entries are missing or not positive integers that fit together.
    """
    dims = {}
    for key in ("n", "m", "n_terms", "dt_ns", "tf_ns"):
        value = meta.get(key)
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise GainTableError(f"metadata '{key}' is {value!r}, expected a positive integer")
        dims[key] = value
    if dims["tf_ns"] % dims["dt_ns"]:
        raise GainTableError(f"metadata dt_ns = {dims['dt_ns']} does not divide tf_ns = "
                             f"{dims['tf_ns']}")
    n, m, rows = dims["n"], dims["m"], dims["tf_ns"] // dims["dt_ns"]
    f8, c16 = np.dtype(np.float64), np.dtype(np.complex128)
    layout = {
        "t_ns": ((rows + 1,), np.dtype(np.int64)), "T0": ((rows + 1, n, n), f8),
        "lyap_v": ((rows, n, n), c16), "lyap_w": ((rows, n, n), c16),
        "lyap_m": ((rows, n, n), c16), "lyap_cond": ((rows,), f8),
        "lyap_kappa_v": ((rows,), f8), "usable": ((rows,), np.dtype(np.bool_)),
        "eps": ((rows, dims["n_terms"] - 1), f8), "a0": ((n, n), f8), "g0": ((n, m), f8),
        "r_inv": ((m, m), f8), "q": ((n, n), f8), "s_f": ((n, n), f8),
    }
    if meta.get("form") == "discrete":
        layout.update({"phi0": ((rows, n, n), f8), "gamma0": ((rows, n, m), f8),
                       "q_d": ((rows, n, n), f8), "m_d": ((rows, n, m), f8),
                       "r_d": ((rows, m, m), f8), "du_ff": ((rows, m), f8)})
    if meta.get("filter"):
        layout.update(_filter_layout(meta["filter"]))
    total = sum(int(np.prod(shape, dtype=object)) for shape, _ in layout.values())
    if total > MAX_TABLE_ELEMENTS:
        raise GainTableError(f"metadata n = {n}, m = {m}, {rows} rows imply {total} elements, "
                             f"beyond the {MAX_TABLE_ELEMENTS} any design makes")
    return layout


def check_layout(meta: dict[str, Any], arrays: dict[str, np.ndarray]) -> None:
    """Every array has the shape and dtype the metadata implies, and the grid times are the
    grid's (k·dt): what the compiled kernels index without bounds checks.

    Raises
    ------
    GainTableError
        Naming the first array that differs, with what it is and what was expected.
    """
    for name, (shape, dtype) in expected_layout(meta).items():
        arr = arrays.get(name)
        if arr is None:
            raise GainTableError(f"it has no '{name}' array")
        if arr.shape != shape or arr.dtype != dtype:
            raise GainTableError(f"array '{name}' is {arr.dtype} {arr.shape}, expected {dtype} "
                                 f"{shape} from its metadata (n = {meta['n']}, m = {meta['m']}, "
                                 f"n_terms = {meta['n_terms']}, {expected_rows(meta)} rows)")
    t_ns = arrays["t_ns"]
    if t_ns[0] != 0 or np.any(np.diff(t_ns) != int(meta["dt_ns"])):
        raise GainTableError(f"array 't_ns' is not the grid 0, dt, 2 dt, … (dt = "
                             f"{meta['dt_ns']} nano-units)")


def expected_rows(meta: dict[str, Any]) -> int:
    """Rows N of the table's grid (tf/dt)."""
    return int(meta["tf_ns"]) // int(meta["dt_ns"])


@dataclass(frozen=True)
class GainTable:
    """A designed gain table. See the module docstring for the arrays."""

    meta: dict[str, Any]
    arrays: dict[str, np.ndarray]
    content_hash: str = field(default="")

    def __post_init__(self) -> None:
        missing = [name for name in ARRAY_NAMES if name not in self.arrays]
        if missing:
            raise GainTableError(f"gain table is missing arrays {missing}")
        check_layout(self.meta, self.arrays)
        if not self.content_hash:
            object.__setattr__(self, "content_hash", compute_hash(self.meta, self.arrays))
        # V, W, M of every cycle adjacent in memory (the compiled kernel's layout), once: the
        # named arrays become views of it, so a long table is held one time, not twice
        names = ("lyap_v", "lyap_w", "lyap_m")
        base = self.arrays["lyap_v"].base
        shape = (self.arrays["lyap_v"].shape[0], 3) + self.arrays["lyap_v"].shape[1:]
        if not (isinstance(base, np.ndarray) and base.shape == shape and base.flags.c_contiguous
                and all(np.shares_memory(self.arrays[name], base) for name in names)):
            base = np.empty(shape, dtype=complex)
            for i, name in enumerate(names):     # one array at a time: freed as it is copied
                base[:, i] = self.arrays[name]
                self.arrays[name] = base[:, i]
        object.__setattr__(self, "lyap_stack", base)

    def __getattr__(self, name: str) -> np.ndarray:
        arrays = self.__dict__.get("arrays")
        if arrays is not None and name in arrays:
            return arrays[name]
        raise AttributeError(name)

    @property
    def cycles(self) -> int:
        """Number of control cycles N."""
        return int(self.arrays["t_ns"].shape[0] - 1)

    @property
    def dt_ns(self) -> int:
        """Cycle period, nanoseconds."""
        return int(self.meta["dt_ns"])

    @property
    def tf_ns(self) -> int:
        """Horizon end tf, nanoseconds."""
        return int(self.meta["tf_ns"])

    @property
    def grid(self) -> dict:
        """The grid in the schedule's own variable and unit: ``variable``, ``unit``, ``step``,
        ``end`` and ``cycles`` (the RLV: X in ft, step 20, end 20000). ``dt_ns`` and ``tf_ns``
        hold the same grid as integers in 1e-9 of that unit (ns for time-scheduled plants; the
        names stay for the file format)."""
        schedule = self.meta.get("schedule", {"variable": "t", "unit": "s"})
        return {"variable": schedule["variable"], "unit": schedule["unit"],
                "step": self.dt_ns * 1e-9, "end": self.tf_ns * 1e-9, "cycles": self.cycles}

    def describe_grid(self) -> str:
        """The grid in words: "1000 cycles over X = 0 … 20000 ft, step 20 ft"."""
        g = self.grid
        return (f"{g['cycles']} cycles over {g['variable']} = 0 … {g['end']:g} {g['unit']}, "
                f"step {g['step']:g} {g['unit']}")

    @property
    def form(self) -> str:
        """"continuous" (the seed's law) or "discrete" (designed for the sampled plant)."""
        return self.meta.get("form", "continuous")

    @property
    def n_terms(self) -> int:
        """Number of series terms the table was designed for (T0 included)."""
        return int(self.meta["n_terms"])


def compute_hash(meta: dict[str, Any], arrays: dict[str, np.ndarray]) -> str:
    """SHA-256 (hex) over the canonical JSON of ``meta`` and every array of
    :func:`array_names`."""
    digest = hashlib.sha256()
    digest.update(json.dumps(meta, sort_keys=True, separators=(",", ":")).encode())
    for name in array_names(meta):
        arr = np.asarray(arrays[name])
        digest.update(f"{name}|{arr.dtype.str}|{arr.shape}|".encode())
        if arr.flags.c_contiguous:
            digest.update(arr.reshape(-1).view(np.uint8))   # the bytes, without a copy of them
        else:       # V, W, M are strided views of one stack: their bytes a block of rows at a time
            for lo in range(0, arr.shape[0], _HASH_ROWS):
                digest.update(np.ascontiguousarray(arr[lo:lo + _HASH_ROWS]).reshape(-1)
                              .view(np.uint8))
    return digest.hexdigest()


#: rows of a strided array copied at a time for its hash (the same bytes, in the same order)
_HASH_ROWS = 4096


def save(table: GainTable, path: str | os.PathLike[str]) -> Path:
    """Write ``table`` to ``path`` (.npz) atomically (write to a sibling, then rename)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    payload = {name: table.arrays[name] for name in array_names(table.meta)}
    payload["meta_json"] = np.array(json.dumps(table.meta, sort_keys=True))
    payload["content_hash"] = np.array(table.content_hash)
    tmp.unlink(missing_ok=True)                # a symbolic link left there is not followed
    try:
        with open(tmp, "xb") as fh:
            np.savez(fh, **payload)
        os.replace(tmp, path)
    except BaseException:                      # a full disk, an interrupt: no .tmp left behind
        tmp.unlink(missing_ok=True)
        raise
    return path


#: the per-cycle factors the compiled kernel wants adjacent (GainTable.lyap_stack)
_STACKED = ("lyap_v", "lyap_w", "lyap_m")


def _read_arrays(data, names: tuple[str, ...]) -> dict[str, np.ndarray]:
    """The table's arrays from an open .npz; V, W, M are read one at a time straight into their
    adjacent stack, so a long table (J2 at 10 Hz: 100 MB of them) is never held twice."""
    arrays = {name: data[name] for name in names if name not in _STACKED}
    first = data[_STACKED[0]]
    stack = np.empty((first.shape[0], len(_STACKED)) + first.shape[1:], dtype=first.dtype)
    stack[:, 0] = first
    del first
    for i, name in enumerate(_STACKED[1:], start=1):
        stack[:, i] = data[name]
    for i, name in enumerate(_STACKED):
        arrays[name] = stack[:, i]
    return arrays


def load(path: str | os.PathLike[str], expected_hash: str | None = None) -> GainTable:
    """Read a gain table and check its content hash.

    Parameters
    ----------
    path : path-like
        An ``.npz`` written by :func:`save`.
    expected_hash : str, optional
        When given, the table's hash must equal it (replay refuses a different table).

    Raises
    ------
    GainTableError
        When the file is unreadable or incomplete, its stored hash does not match its content, or
        it differs from ``expected_hash``.
    """
    try:
        with np.load(path, allow_pickle=False) as data:
            meta = json.loads(str(data["meta_json"]))
            if not isinstance(meta, dict):
                raise GainTableError(f"gain table '{path}': its metadata is a "
                                     f"{type(meta).__name__}, expected a JSON object")
            if meta.get("format_version") != FORMAT_VERSION:
                raise GainTableError(f"gain table '{path}': format_version "
                                     f"{meta.get('format_version')!r}, expected {FORMAT_VERSION}")
            _check_headers(data, meta, path)
            arrays = _read_arrays(data, array_names(meta))
            stored = str(data["content_hash"])
    except GainTableError:
        raise
    except OSError as exc:
        raise GainTableError(f"gain table '{path}': cannot be read ({exc.strerror or exc})") from exc
    except KeyError as exc:
        raise GainTableError(f"gain table '{path}': incomplete, it has no {exc} array (a file "
                             f"from another program, or damaged)") from exc
    except (ValueError, EOFError, zipfile.BadZipFile) as exc:
        raise GainTableError(f"gain table '{path}': not a gain-table file (expected the .npz "
                             f"that 'thetad design' or a run writes)") from exc
    actual = compute_hash(meta, arrays)
    if actual != stored:
        raise GainTableError(f"gain table '{path}': content hash {actual[:16]}… does not match the "
                             f"stored {stored[:16]}… (file altered or damaged)")
    if expected_hash is not None and actual != expected_hash:
        raise GainTableError(f"gain table '{path}': hash {actual[:16]}… differs from the expected "
                             f"{expected_hash[:16]}…")
    try:
        return GainTable(meta=meta, arrays=arrays, content_hash=actual)
    except GainTableError as exc:
        raise GainTableError(f"gain table '{path}': {exc}") from None


def _check_headers(data, meta: dict[str, Any], path) -> None:
    """Every array's stored shape and dtype (its .npy header, read without its data) is what
    the metadata implies: a crafted header claiming billions of elements is refused before
    anything is allocated, and no kernel ever sees an array of another shape."""
    try:
        layout = expected_layout(meta)
    except GainTableError as exc:
        raise GainTableError(f"gain table '{path}': {exc}") from None
    for name, (shape, dtype) in layout.items():
        member = f"{name}.npy"
        if member not in data.zip.namelist():
            raise GainTableError(f"gain table '{path}': incomplete, it has no '{name}' array (a "
                                 f"file from another program, or damaged)")
        with data.zip.open(member) as fh:
            version = np.lib.format.read_magic(fh)
            read = (np.lib.format.read_array_header_1_0 if version == (1, 0)
                    else np.lib.format.read_array_header_2_0)
            stored_shape, _, stored_dtype = read(fh)
        if tuple(stored_shape) != shape or stored_dtype != dtype:
            raise GainTableError(f"gain table '{path}': array '{name}' is {stored_dtype} "
                                 f"{tuple(stored_shape)}, "
                                 f"expected {dtype} {shape} from its metadata (n = {meta['n']}, "
                                 f"m = {meta['m']}, n_terms = {meta['n_terms']}, "
                                 f"{expected_rows(meta)} rows)")
