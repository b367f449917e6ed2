"""Results files of the experiments: one HDF5 file per run (h5py), written as the run goes.

Every experiment (crushing, the oedometer, studies) has the same shape: a parameters dataclass ->
a run that appends to its results file as it produces data -> a table -> a figure. This module is
the file part, so that all experiments store their results the same way:

- root attributes ``experiment`` (its name), ``grainbreak_version``, ``created`` (UTC, ISO 8601) and
  ``parameters`` (the parameters dataclass as JSON; :func:`read_parameters` reads it back);
- *series*: groups of 1-D (or N-D, first axis growing) datasets that grow one row at a time
  (:meth:`ResultsFile.append`), each append flushed to disk, so a run killed at any moment leaves a
  readable file holding every row appended before;
- plain datasets and groups for everything else (:meth:`ResultsFile.write`).

Layout conventions: names are ``/``-separated HDF5 paths; a series group holds one dataset per
column, all of the same length (the rows appended so far).
"""
from __future__ import annotations

import dataclasses
import datetime
import json
import os
from pathlib import Path

import h5py
import numpy as np

__all__ = ["ResultsFile", "read_parameters", "read_series", "open_results"]


def _json_default(value):
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (np.floating,)):
        return float(value)
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"cannot store {type(value).__name__} in a results file's parameters")


def _parameters_json(parameters):
    if dataclasses.is_dataclass(parameters):
        parameters = dataclasses.asdict(parameters)
    return json.dumps(parameters, default=_json_default, sort_keys=True)


class ResultsFile:
    """An HDF5 results file being written (a context manager).

    path: the file; experiment: the experiment's name; parameters: a dataclass or dict (stored as
    JSON). mode ``"w"`` creates (or truncates) the file and writes the root attributes; ``"a"``
    reopens an existing results file to continue it (``resume``), checking that it is one.
    """

    def __init__(self, path, experiment, parameters=None, mode="w"):
        from . import __version__

        self.path = Path(path)
        if mode == "w":
            parent = self.path.parent
            try:
                parent.mkdir(parents=True, exist_ok=True)
            except OSError as exc:
                raise ValueError(f"{parent}: cannot create the output folder ({exc})") from exc
            if not os.access(parent, os.W_OK):
                raise ValueError(f"{parent}: output folder is not writable")
            try:
                self._h5 = h5py.File(self.path, "w")
            except OSError as exc:
                raise ValueError(f"{self.path}: cannot create the results file ({exc})") from exc
            self._h5.attrs["experiment"] = experiment
            self._h5.attrs["grainbreak_version"] = __version__
            self._h5.attrs["created"] = datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")
            self._h5.attrs["parameters"] = _parameters_json(parameters if parameters is not None else {})
            self._h5.flush()
        elif mode == "a":
            self._h5 = open_results(self.path, experiment, mode="a")
        else:
            raise ValueError(f"ResultsFile: mode must be 'w' or 'a', got {mode!r}")

    @property
    def h5(self):
        """The underlying h5py.File."""
        return self._h5

    def append(self, series, **columns):
        """Appends one row to the series group ``series``: each keyword is a column (a scalar, or an
        array of fixed shape for N-D columns). The first append creates the datasets; later ones
        must give the same columns. Flushed to disk before returning."""
        group = self._h5.require_group(series)
        if len(group.keys()) and set(group.keys()) != set(columns):
            raise ValueError(f"{self.path}:{series}: columns {sorted(columns)} differ from the series' "
                             f"{sorted(group.keys())}")
        for name, value in columns.items():
            value = np.asarray(value)
            if name not in group:
                dtype = h5py.string_dtype() if value.dtype.kind in "US" else value.dtype
                group.create_dataset(name, shape=(0,) + value.shape, maxshape=(None,) + value.shape,
                                     dtype=dtype, chunks=(max(1, 4096 // max(1, value.size)),) + value.shape)
            dataset = group[name]
            n = dataset.shape[0]
            dataset.resize(n + 1, axis=0)
            dataset[n] = value
        self._h5.flush()

    def write(self, name, data=None, attrs=None, **arrays):
        """Writes a dataset ``name`` (``data``), or a group ``name`` of datasets (``arrays``), with
        optional attributes; replaces what was there. Flushed to disk before returning."""
        if name in self._h5:
            del self._h5[name]
        if data is not None:
            node = self._h5.create_dataset(name, data=np.asarray(data))
        else:
            node = self._h5.create_group(name)
            for key, value in arrays.items():
                node.create_dataset(key, data=np.asarray(value))
        for key, value in (attrs or {}).items():
            node.attrs[key] = value
        self._h5.flush()
        return node

    def truncate(self, series, rows):
        """Keeps the first ``rows`` rows of every column of ``series`` (a resumed run drops the rows
        written after its checkpoint). Flushed to disk before returning."""
        if series in self._h5:
            for dataset in self._h5[series].values():
                if dataset.shape[0] > rows:
                    dataset.resize(rows, axis=0)
        self._h5.flush()

    def delete(self, name):
        """Removes the dataset or group ``name`` if present."""
        if name in self._h5:
            del self._h5[name]
            self._h5.flush()

    def flush(self):
        self._h5.flush()

    def close(self):
        if self._h5.id.valid:
            self._h5.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def open_results(path, experiment=None, mode="r"):
    """Opens a results file (h5py.File), checking that it is one (and of ``experiment`` if given):
    anything else is a ValueError naming the file."""
    path = Path(path)
    try:
        h5 = h5py.File(path, mode)
    except (OSError, FileNotFoundError) as exc:
        raise ValueError(f"{path}: not a readable grainbreak results file ({exc})") from exc
    if "experiment" not in h5.attrs or "parameters" not in h5.attrs:
        h5.close()
        raise ValueError(f"{path}: not a grainbreak results file (no experiment/parameters attributes)")
    found = h5.attrs["experiment"]
    if experiment is not None and found != experiment:
        h5.close()
        raise ValueError(f"{path}: a results file of experiment {found!r}, not {experiment!r}")
    return h5


def read_parameters(path_or_h5):
    """The parameters dict stored in a results file."""
    if isinstance(path_or_h5, h5py.File):
        return json.loads(path_or_h5.attrs["parameters"])
    with open_results(path_or_h5) as h5:
        return json.loads(h5.attrs["parameters"])


def read_series(path_or_h5, series):
    """Every column of a series as a dict of numpy arrays (strings decoded)."""
    def read(h5):
        if series not in h5:
            raise ValueError(f"{h5.filename}: no series {series!r}")
        out = {}
        for name, dataset in h5[series].items():
            values = dataset[()]
            if h5py.check_string_dtype(dataset.dtype) is not None:
                values = np.array([v.decode() if isinstance(v, bytes) else v for v in values], dtype=object)
            out[name] = values
        return out

    if isinstance(path_or_h5, h5py.File):
        return read(path_or_h5)
    with open_results(path_or_h5) as h5:
        return read(h5)

