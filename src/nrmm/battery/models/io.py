"""Battery cell models as versioned JSON files (never pickle), validated on load.

Layout (``format = "nrmm.battery-model"``, ``version = 2``)::

    {"format": ..., "version": 2, "kind": "lmn" | "ecm2rc", "created_by": "nrmm x.y",
     "model": {...}}

For ``lmn``, ``model`` holds ``dt_s, capacity_Ah, coulombic_efficiency,
relaxation_time_constant_s, stability_bound, structure`` (:meth:`LmnStructure.to_dict`),
``network`` (inputs, partition columns, ``k_sigma``, output order, scalers, partition bounds,
``theta``) and the training record (``history, splits, training, refinement``). Floats are
written with ``repr`` precision, so a loaded model reproduces the saved one's outputs exactly.

Version 1 LMN files (regressors with linearly dependent SoC and relaxation lags, no stability
bound) are refused with a message to refit; version 1 ``ecm2rc`` files are read unchanged.
Loading an LMN whose local models violate its stored stability bound warns.
"""

from __future__ import annotations

import json
import os
import tempfile
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from nrmm.battery.models.cell import LmnCellModel
from nrmm.battery.models.ecm import Ecm2RcModel
from nrmm.battery.models.lmn import InputTerm, LocalModelNetwork
from nrmm.battery.models.stability import stability_margin
from nrmm.battery.models.structures import LmnStructure

__all__ = ["FORMAT", "VERSION", "load_model", "model_from_dict", "model_to_dict", "save_model"]

FORMAT = "nrmm.battery-model"
VERSION = 2


def model_to_dict(model: LmnCellModel | Ecm2RcModel) -> dict[str, Any]:
    """The JSON-ready description of a fitted model."""
    if isinstance(model, Ecm2RcModel):
        body = model.parameters()
    elif isinstance(model, LmnCellModel):
        model._check_fitted()
        net = model.network_
        body = {
            "dt_s": net.dt_s,
            "capacity_Ah": model.capacity_Ah_,
            "coulombic_efficiency": float(model.coulombic_efficiency_),
            "relaxation_time_constant_s": model.relaxation_time_constant_s_,
            "stability_bound": getattr(model, "stability_bound_", None),
            "structure": model.structure_.to_dict(),
            "network": {
                "inputs": [
                    {"column": t.column, "order": t.order, "delay": t.delay} for t in net.inputs
                ],
                "partition_columns": list(net.partition_columns),
                "k_sigma": net.k_sigma.tolist(),
                "output_order": net.output_order,
                "scalers": {k: list(v) for k, v in net.scalers.items()},
                "lower": net.lower.tolist(),
                "upper": net.upper.tolist(),
                "theta": net.theta.tolist(),
            },
            "history": list(getattr(model, "history_", [])),
            "splits": list(getattr(model, "splits_", [])),
            "training": dict(getattr(model, "training_", {})),
            "refinement": list(getattr(model, "refinement_", [])),
        }
    else:
        raise TypeError(f"expected an LmnCellModel or Ecm2RcModel, got {type(model).__name__}")
    return {
        "format": FORMAT,
        "version": VERSION,
        "kind": model.kind,
        "created_by": f"nrmm {_version()}",
        "model": body,
    }


def model_from_dict(data: Any, source: str = "<dict>") -> LmnCellModel | Ecm2RcModel:
    """A fitted model from its description; ValueError naming ``source`` on bad content."""
    if not isinstance(data, dict):
        raise ValueError(f"{source}: expected a JSON object, got {type(data).__name__}")
    if data.get("format") != FORMAT:
        raise ValueError(f"{source}: expected format {FORMAT!r}, got {data.get('format')!r}")
    kind = data.get("kind")
    if data.get("version") == 1 and kind == "lmn":
        raise ValueError(
            f"{source}: an LMN model file of version 1 (a regressor with linearly dependent SoC "
            "and relaxation lags, no stability bound); this nrmm reads version 2: refit the "
            "model with `nrmm battery identify`"
        )
    if data.get("version") not in (1, VERSION):
        raise ValueError(
            f"{source}: unsupported model file version {data.get('version')!r} "
            f"(this nrmm reads version {VERSION})"
        )
    body = data.get("model")
    if not isinstance(body, dict):
        raise ValueError(f"{source}: expected an object under 'model'")
    try:
        if kind == "ecm2rc":
            return Ecm2RcModel.from_parameters(body)
        if kind == "lmn":
            return _lmn_from_dict(body, source)
    except (ValueError, TypeError, KeyError) as err:
        raise ValueError(f"{source}: invalid {kind} model: {err}") from None
    raise ValueError(f"{source}: expected kind 'lmn' or 'ecm2rc', got {kind!r}")


def save_model(model: LmnCellModel | Ecm2RcModel, path: str | os.PathLike[str]) -> Path:
    """Write the model to ``path`` as JSON, atomically; return the path."""
    path = Path(path)
    text = json.dumps(model_to_dict(model), indent=1, allow_nan=False)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    with os.fdopen(fd, "w") as handle:
        handle.write(text)
    os.replace(tmp, path)
    return path


def load_model(path: str | os.PathLike[str]) -> LmnCellModel | Ecm2RcModel:
    """Read and validate a model file written by :func:`save_model`."""
    path = Path(path)
    if not path.exists():
        raise ValueError(f"{path}: no such model file")
    try:
        data = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise ValueError(f"{path}: not a JSON model file ({err})") from None
    return model_from_dict(data, source=str(path))


def _lmn_from_dict(body: dict[str, Any], source: str) -> LmnCellModel:
    for key in ("dt_s", "capacity_Ah", "coulombic_efficiency", "structure", "network"):
        if key not in body:
            raise ValueError(f"missing field {key!r}")
    structure = LmnStructure.from_dict(body["structure"])
    n = body["network"]
    inputs = [InputTerm(str(t["column"]), int(t["order"]), int(t["delay"])) for t in n["inputs"]]
    if [t.column for t in inputs] != [t.column for t in structure.inputs]:
        raise ValueError("network inputs do not match the structure's input space")
    if list(n["partition_columns"]) != [p.column for p in structure.partitions]:
        raise ValueError("network partition columns do not match the structure's partition space")
    network = LocalModelNetwork(
        inputs=inputs,
        partition_columns=[str(c) for c in n["partition_columns"]],
        k_sigma=np.asarray(n["k_sigma"], float),
        output_order=int(n["output_order"]),
        scalers={str(k): (float(v[0]), float(v[1])) for k, v in n["scalers"].items()},
        lower=np.asarray(n["lower"], float),
        upper=np.asarray(n["upper"], float),
        theta=np.asarray(n["theta"], float),
        dt_s=float(body["dt_s"]),
    )
    capacity = float(body["capacity_Ah"])
    if not capacity > 0.0:
        raise ValueError(f"capacity_Ah: expected > 0, got {capacity}")
    tau = body.get("relaxation_time_constant_s")
    tau = None if tau is None else float(tau)
    if structure.uses_relaxation and (tau is None or not tau > 0.0):
        raise ValueError("the structure uses the relaxation input but no positive τ is stored")
    bound = body.get("stability_bound")
    if bound is not None:
        bound = float(bound)
        margin = stability_margin(network.theta, network.output_order, bound)
        if margin < -1e-12:
            warnings.warn(
                f"{source}: a local model violates the stored stability bound "
                f"Σ|a| <= {bound:.6g} by {-margin:.3g}: its free run may diverge; refit it",
                stacklevel=3,
            )
    extra: dict[str, Any] = {k: body.get(k) or {} for k in ("history", "splits", "training")}
    extra["stability_bound"] = bound
    extra["refinement"] = body.get("refinement") or []
    return LmnCellModel.from_parts(
        network, structure, capacity, tau, float(body["coulombic_efficiency"]), extra=extra
    )


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("nrmm")
    except PackageNotFoundError:
        return "unknown"
