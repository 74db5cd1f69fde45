"""Gain tables designed once: a content-addressed cache of designs.

A run that designs its gain table first asks the cache for a table of the same design: the key
is the SHA-256 of everything the design reads (:func:`design_key`: the design inputs, with the
split's A0 and g0 and the weights to the bit; for ``d_terms = "auto"`` the initial state, its
envelope, the actuator limits and the law's settings the choice predicts with; a user plant's
file by its SHA-256) and of the flight software's code itself (every module of ``fsw``, by
content), so a table of another design, another plant model or other design code is never
taken. The plant's factorization is checked on a hit too (the inputs the key is made of are the
checked ones); a user plant whose file cannot be read is never cached. A hit is copied to the
run's gains file and loaded through the same checks as any table
(:func:`fsw.gains.match.load_matching`: its content hash, its layout, its design inputs).

Where: ``$THETAD_DESIGN_CACHE`` (a folder; ``off`` turns the cache off), else
``$XDG_CACHE_HOME/thetad/designs``, else ``~/.cache/thetad/designs``. Entries are written
whole (a temporary file renamed into place), so a cut write leaves no entry; a damaged entry
is refused by the table's own hash check and designed anew.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import tempfile
from functools import lru_cache
from pathlib import Path

import numpy as np

from config.plan import RunPlan
from fsw.gains.design import DesignInputs
from fsw.plant import is_builtin_plant

#: the environment variable naming the cache folder (or "off")
ENV = "THETAD_DESIGN_CACHE"


def cache_dir() -> Path | None:
    """The cache folder, or None when the cache is off."""
    chosen = (os.environ.get(ENV) or "").strip()
    if chosen:
        return None if chosen.lower() == "off" else Path(chosen)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "thetad" / "designs"


@lru_cache(maxsize=1)
def _code_digest() -> str:
    """SHA-256 of every source of the flight software (``fsw/**/*.py``: the design, the plants,
    the laws the automatic D terms predict with, what they import), by path, in path order."""
    import fsw

    root = Path(fsw.__file__).parent
    digest = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        digest.update(str(path.relative_to(root)).encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()


def _exact(value):
    """``value`` in JSON with every float exact (its hex form) and arrays as nested lists."""
    if isinstance(value, np.ndarray):
        return {"shape": list(value.shape), "hex": [float(v).hex() for v in value.ravel()]}
    if isinstance(value, float):
        return float(value).hex()
    if isinstance(value, dict):
        return {str(k): _exact(v) for k, v in sorted(value.items(), key=lambda kv: str(kv[0]))}
    if isinstance(value, (list, tuple)):
        return [_exact(v) for v in value]
    return value


def design_key(plan: RunPlan, inputs: DesignInputs, x0: np.ndarray) -> str | None:
    """The cache key of the design :func:`sim.engine.boot.design_table` makes of ``plan`` from
    ``inputs``, its design completed about the initial flight-model state ``x0`` (module
    docstring); None for a user plant whose file cannot be read (its code cannot be in the
    key: not cached)."""
    plant_file = plan.plant_file or {}
    if not is_builtin_plant(type(plan.plant)) and "plant_sha256" not in plant_file:
        return None
    w = inputs.weights
    material = {
        "code": _code_digest(), "plant": inputs.plant_name, "params": inputs.plant_params,
        "plant_file": plant_file.get("plant_sha256"),
        "a0": inputs.a0, "g0": inputs.g0, "Q": w.Q, "R": w.R, "S_f": w.S_f,
        "grid": [inputs.dt_ns, inputs.tf_ns], "n_terms": inputs.n_terms,
        "d_terms": plan.design.d_terms, "d_k": inputs.d_k, "d_l": inputs.d_l,
        "limits": [inputs.cond_max, inputs.kappa_max, inputs.ill_conditioned],
        "schedule": list(inputs.schedule), "form": inputs.form,
        "reference": (None if inputs.reference_z0 is None
                      else [type(plan.plant).__qualname__, inputs.reference_z0]),
    }
    auto = plan.auto_d
    if auto is not None:                       # what the automatic choice predicts with
        material["auto"] = {"x0": np.asarray(x0, dtype=float), "envelope": auto.envelope,
                            "saturation": auto.limits.saturation,
                            "rate_limit": auto.limits.rate_limit,
                            "settings": repr(auto.settings)}
    if plan.cfg.estimator == "thetad":         # the filter's table is stored with the law's
        from fsw.estimation.filter_table import filter_inputs, filter_split

        material["filter"] = filter_inputs(filter_split(inputs.a0, inputs.g0, plan.navigation),
                                           plan.navigation)
    text = json.dumps(_exact(material), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


def fetch(key: str, gains_path: str | os.PathLike[str]) -> bool:
    """Copy the cached table of ``key`` to ``gains_path``; False when there is none (or the
    cache is off)."""
    folder = cache_dir()
    entry = None if folder is None else folder / f"{key}.npz"
    if entry is None or not entry.is_file():
        return False
    shutil.copyfile(entry, gains_path)
    return True


def store(key: str, gains_path: str | os.PathLike[str]) -> None:
    """Keep the table at ``gains_path`` as the design of ``key`` (whole or not at all; a
    cache folder that cannot be written is passed over: the run has its table)."""
    folder = cache_dir()
    if folder is None:
        return
    try:
        folder.mkdir(parents=True, exist_ok=True)
        handle, tmp = tempfile.mkstemp(dir=folder, suffix=".part")
        os.close(handle)
        shutil.copyfile(gains_path, tmp)
        os.replace(tmp, folder / f"{key}.npz")
    except OSError:
        return


def forget(key: str) -> None:
    """Remove the entry of ``key`` (a damaged one: the run designs anew)."""
    folder = cache_dir()
    if folder is not None:
        (folder / f"{key}.npz").unlink(missing_ok=True)
