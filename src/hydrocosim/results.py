"""Results of a run: a time vector and one column per recorded variable, written atomically as CSV."""
from __future__ import annotations

import os
import tempfile
from contextlib import contextmanager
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
        with replaced_atomically(path) as tmp, open(tmp, "w", encoding="utf-8", newline="") as f:
            self.write_rows(f)
        return path

    def write_rows(self, f) -> None:
        """The CSV text (a header line, then one row per time) into an open text file."""
        f.write(",".join(["time"] + self.names) + "\n")
        np.savetxt(f, np.column_stack([self.time, self.values]), delimiter=",", fmt="%.17g")


@contextmanager
def replaced_atomically(path):
    """A temporary sibling of path for the block to write, renamed over path when the block ends without an
    error, with the mode a new file gets (0666 less the umask, where mkstemp's is 0600); removed otherwise. An
    OSError that names no file (a full disk, a file too large), or the temporary one, names path."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    try:
        yield Path(tmp)
        os.chmod(tmp, 0o666 & ~umask())
        os.replace(tmp, path)
    except OSError as error:
        if not error.filename or error.filename == tmp:
            error.filename = str(path)
        raise
    finally:
        Path(tmp).unlink(missing_ok=True)


def umask():
    """The process's umask, read without setting it where Linux shows it (other threads create files too)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    mask = os.umask(0o077)
    os.umask(mask)
    return mask


def read_csv(path: str | Path) -> Results:
    """Results from a CSV written by write_csv."""
    path = Path(path)
    with open(path, encoding="utf-8") as f:
        header = f.readline().strip().split(",")
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    return Results(data[:, 0], header[1:], data[:, 1:], complete=not path.name.endswith(".partial.csv"))
