"""reprdice's on-disk dataset format: one compressed ``.npz`` with its JSON metadata inside.

Arrays: ``observations``, ``actions``, ``rewards``, ``episode_lengths``, ``terminated``,
``truncated`` (see :class:`~reprdice.data.dataset.EpisodeDataset`) and ``metadata_json``, the
UTF-8 JSON of the metadata (task, source policy, seed, episode returns, format version),
and where the dataset has them the optional arrays of
:data:`~reprdice.data.dataset.OPTIONAL_ARRAYS` (simulator states, counterfactuals). A file
without those is a plain dataset, so files written before they existed still load.
Keeping metadata in the same file makes a write one atomic rename: a reader never sees a
dataset without its description, and a failed write leaves nothing behind.
"""

from __future__ import annotations

import json
import os
import tempfile
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from reprdice.data.dataset import FORMAT_VERSION, OPTIONAL_ARRAYS, DatasetError, EpisodeDataset

_ARRAYS = ("observations", "actions", "rewards", "episode_lengths", "terminated", "truncated")


def _process_umask() -> int:
    # os.umask can only be read by setting it; done once, at import.
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


_UMASK = _process_umask()


def atomic_write(path: str | os.PathLike, write: Callable[[Path], None]) -> Path:
    """Call ``write(tmp)`` on a temporary file beside ``path`` and rename it into place.

    On any error the temporary file is removed and ``path`` is untouched. The file gets the
    permissions a plain ``open(path, "w")`` would give it (an existing file's own, else
    0o666 less the umask), not the temporary file's owner-only 0o600: a dataset or result
    written by the dashboard's user stays readable by the others who use it.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        mode = path.stat().st_mode & 0o7777 if path.exists() else 0o666 & ~_UMASK
        write(tmp)
        os.chmod(tmp, mode)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def save_dataset(dataset: EpisodeDataset, path: str | os.PathLike) -> Path:
    """Write ``dataset`` to ``path`` (``.npz``) atomically; the bytes depend only on the data.
    A path that names a directory, or lies under a file, is a :class:`DatasetError`."""
    path = Path(path)
    if path.is_dir():
        raise DatasetError(f"{path} is a directory; name the dataset file to write")
    for parent in path.parents:
        if parent.exists():
            if not parent.is_dir():
                raise DatasetError(f"cannot write {path}: {parent} is a file, not a directory")
            break
    dataset.validate()
    meta = dict(dataset.metadata)
    meta["format_version"] = FORMAT_VERSION
    meta["episode_returns"] = [float(r) for r in dataset.episode_returns]
    meta.setdefault("num_episodes", dataset.num_episodes)
    meta["num_episodes"] = dataset.num_episodes
    meta["num_transitions"] = dataset.num_transitions
    meta_bytes = json.dumps(meta, sort_keys=True, indent=1).encode()
    arrays = {name: getattr(dataset, name) for name in _ARRAYS}
    arrays.update({name: getattr(dataset, name) for name in OPTIONAL_ARRAYS
                   if getattr(dataset, name) is not None})
    arrays["metadata_json"] = np.frombuffer(meta_bytes, dtype=np.uint8)

    def write(tmp: Path) -> None:
        # np.savez_compressed stamps the current time into each zip entry; writing the
        # entries ourselves with a fixed date makes equal datasets equal bytes.
        with zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_DEFLATED) as archive:
            for name, array in arrays.items():
                info = zipfile.ZipInfo(f"{name}.npy", date_time=(1980, 1, 1, 0, 0, 0))
                info.compress_type = zipfile.ZIP_DEFLATED
                with archive.open(info, "w") as handle:
                    np.lib.format.write_array(handle, np.ascontiguousarray(array),
                                              allow_pickle=False)

    dataset.metadata = meta
    return atomic_write(path, write)


def read_metadata(path: str | os.PathLike) -> dict[str, Any]:
    """The metadata of a reprdice dataset file without loading its arrays."""
    with _open_npz(path) as data:
        return _metadata(data, path)


def load_dataset(path: str | os.PathLike) -> EpisodeDataset:
    """Load a file written by :func:`save_dataset`; raise :class:`DatasetError` if it is not one."""
    with _open_npz(path) as data:
        missing = [k for k in (*_ARRAYS, "metadata_json") if k not in data.files]
        if missing:
            raise DatasetError(f"{path}: not a reprdice dataset, missing key(s) {', '.join(missing)}")
        meta = _metadata(data, path)
        version = meta.get("format_version")
        if version != FORMAT_VERSION:
            raise DatasetError(f"{path}: format version {version!r} is not {FORMAT_VERSION}")
        try:
            return EpisodeDataset(**{k: data[k] for k in _ARRAYS},
                                  **{k: data[k] for k in OPTIONAL_ARRAYS if k in data.files},
                                  metadata=meta)
        except DatasetError as error:
            raise DatasetError(f"{path}: {error}") from None


def _open_npz(path: str | os.PathLike):
    path = Path(path)
    if not path.is_file():
        raise DatasetError(f"{path}: no such file")
    try:
        return np.load(path, allow_pickle=False)
    except (OSError, ValueError, zipfile.BadZipFile) as error:
        raise DatasetError(f"{path}: not a readable .npz file ({error})") from None


def _metadata(data: Any, path: str | os.PathLike) -> dict[str, Any]:
    if "metadata_json" not in data.files:
        raise DatasetError(f"{path}: not a reprdice dataset, missing key metadata_json")
    try:
        return json.loads(bytes(data["metadata_json"]).decode())
    except (UnicodeDecodeError, json.JSONDecodeError) as error:
        raise DatasetError(f"{path}: metadata is not valid JSON ({error})") from None
