"""Results of a run: a time vector and one column per recorded variable, written atomically as CSV."""
from __future__ import annotations

import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np


@dataclass
class Results:
    time: np.ndarray
    names: list[str]  # "<instance>.<variable>"
    values: np.ndarray  # shape (len(time), len(names))
    stats: dict = field(default_factory=dict)
    complete: bool = True

    def column(self, name: str) -> np.ndarray:
        return self.values[:, self.names.index(name)]

    def __getitem__(self, name: str) -> np.ndarray:
        return self.time if name == "time" else self.column(name)

    def write_csv(self, path: str | Path) -> Path:
        """Write time first, then the columns; a run that did not finish goes to *.partial.csv."""
        path = Path(path)
        if not self.complete:
            path = path.with_name(path.stem + ".partial.csv")
        path.parent.mkdir(parents=True, exist_ok=True)
        data = np.column_stack([self.time, self.values])
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
        try:
            with os.fdopen(fd, "w", encoding="utf-8", newline="") as f:
                f.write(",".join(["time"] + self.names) + "\n")
                np.savetxt(f, data, delimiter=",", fmt="%.17g")
            umask = os.umask(0)
            os.umask(umask)
            os.chmod(tmp, 0o666 & ~umask)
            os.replace(tmp, path)
        except OSError as error:  # a write that fails (a full disk, a file too large) names no file
            Path(tmp).unlink(missing_ok=True)
            error.filename = error.filename if error.filename and error.filename != tmp else str(path)
            raise
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
        return path


def read_csv(path: str | Path) -> Results:
    """Results from a CSV written by write_csv."""
    path = Path(path)
    with open(path, encoding="utf-8") as f:
        header = f.readline().strip().split(",")
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    return Results(data[:, 0], header[1:], data[:, 1:], complete=not path.name.endswith(".partial.csv"))
