"""What an output folder's manifest proves BodyShape wrote there, and removing only that.

The manifest (:data:`MANIFEST`, ``.bodyshape-output.json``) is a file like
any other: anyone who can write the folder can write it, so it is read as a
claim to be checked, never as a list of paths to delete.

* An entry is a **plain name** inside the folder: no separator, no ``..``,
  no ``.``, nothing a path could climb out of the folder with. A manifest
  naming anything else is no manifest at all.
* Each entry records what was written: a regular file and its size in
  bytes (``{"name": "a.ply", "size": 669123}``); a folder, every file
  under it with its size. An entry is ours only while it still is that:
  a link, a device, a FIFO, a socket, a file of another size, or a folder
  holding anything unlisted is somebody else's, whatever its name.
* Nothing is removed recursively: a folder entry is emptied file by
  checked file, then removed if empty.

Manifests written before sizes were recorded list bare names; their
regular files are still recognised (by name and type), never their
folders.
"""

from __future__ import annotations

import json
import os
import stat
from pathlib import Path

#: Inside every output folder BodyShape finished: what it wrote there.
MANIFEST = ".bodyshape-output.json"
#: Read no more of a manifest than this (a real one lists a few thousand names).
MANIFEST_LIMIT = 16 << 20
#: The manifest's own format; 1 was a list of bare names.
MANIFEST_FORMAT = 2


def plain_name(name) -> bool:
    """Whether ``name`` names an entry of its folder and nothing else."""
    return (isinstance(name, str) and name not in ("", ".", "..") and "/" not in name
            and os.sep not in name and (os.altsep is None or os.altsep not in name)
            and "\0" not in name and len(name) <= 255)


def read_json_capped(path: Path, limit: int = MANIFEST_LIMIT):
    """The JSON document in regular file ``path``, or None (missing, too big, damaged, a link)."""
    try:
        if not stat.S_ISREG(os.lstat(path).st_mode):
            return None
        with open(path, "rb") as fh:
            data = fh.read(limit + 1)
        if len(data) > limit:
            return None
        return json.loads(data.decode("utf-8"))
    except (OSError, ValueError, RecursionError):
        return None


def _record(folder: Path, name: str) -> dict | None:
    """What a folder entry is now, as a manifest records it (None: neither file nor folder)."""
    path = folder / name
    st = os.lstat(path)
    if stat.S_ISREG(st.st_mode):
        return {"name": name, "size": st.st_size}
    if not stat.S_ISDIR(st.st_mode):
        return None
    files = {}
    for root, dirs, names in os.walk(path):
        rel = os.path.relpath(root, folder)
        for n in names + [d for d in dirs if os.path.islink(os.path.join(root, d))]:
            p = os.path.join(root, n)
            s = os.lstat(p)
            if not stat.S_ISREG(s.st_mode):
                return None      # we never write links or special files
            files[f"{rel}/{n}"] = s.st_size
    return {"name": name, "files": files}


def manifest_document(folder: Path, names: list[str]) -> dict:
    """The manifest of ``names`` (entries of ``folder``, as written now)."""
    entries = []
    for name in sorted(names):
        rec = _record(folder, name)
        if rec is not None:
            entries.append(rec)
    return {"written_by": "bodyshape", "format": MANIFEST_FORMAT, "entries": entries}


def write_manifest(folder: Path, names: list[str]) -> None:
    """Write ``folder``'s manifest, listing ``names``."""
    doc = manifest_document(folder, names)
    (folder / MANIFEST).write_text(json.dumps(doc, indent=1) + "\n", encoding="utf-8")


def read_manifest(folder: Path) -> dict[str, dict | None] | None:
    """The entries ``folder``'s manifest claims, by name, or None if it has no valid one.

    Each value is the entry's record (``size`` or ``files``), or None for a
    bare name of a format-1 manifest. A manifest with any entry that is not
    a plain name, or a record of the wrong shape, is not valid: one bad
    entry makes the whole claim worthless.
    """
    doc = read_json_capped(folder / MANIFEST)
    if not isinstance(doc, dict) or not isinstance(doc.get("entries"), list):
        return None
    claims: dict[str, dict | None] = {}
    for entry in doc["entries"]:
        if isinstance(entry, str):
            name, rec = entry, None
        elif isinstance(entry, dict):
            name, rec = entry.get("name"), entry
            size, files = rec.get("size"), rec.get("files")
            sized = isinstance(size, int) and not isinstance(size, bool) and size >= 0
            listed = isinstance(files, dict) and all(
                isinstance(k, str) and isinstance(v, int) and not isinstance(v, bool)
                for k, v in files.items())
            if sized == listed:          # exactly one of the two
                return None
        else:
            return None
        if not plain_name(name) or name == MANIFEST:
            return None
        claims[name] = rec
    return claims


def is_ours(folder: Path, name: str, claims: dict[str, dict | None]) -> bool:
    """Whether entry ``name`` of ``folder`` is still what the manifest says BodyShape wrote."""
    if name not in claims:
        return False
    try:
        now = _record(folder, name)
    except OSError:
        return False
    if now is None:
        return False
    claim = claims[name]
    if claim is None:                     # format 1: a bare name, files only
        return "size" in now
    if "size" in claim:
        return now.get("size") == claim["size"]
    return now.get("files") == claim["files"]


def remove_checked(folder: Path, name: str, claims: dict[str, dict | None]) -> bool:
    """Remove entry ``name`` if it is ours (:func:`is_ours`); True if it is gone.

    A folder entry is emptied one listed file at a time and then removed
    with ``rmdir``, so a file that appears in it meanwhile stops the
    removal instead of being lost.
    """
    if not is_ours(folder, name, claims):
        return False
    path = folder / name
    claim = claims[name]
    if claim is None or "size" in claim:
        path.unlink()
        return True
    for rel in claim["files"]:
        p = folder / rel
        if os.path.lexists(p) and stat.S_ISREG(os.lstat(p).st_mode):
            p.unlink()
    for root, dirs, _ in sorted(os.walk(path, topdown=False), key=lambda t: -len(t[0])):
        for d in dirs:
            try:
                os.rmdir(os.path.join(root, d))
            except OSError:
                pass
    try:
        os.rmdir(path)
    except OSError:
        return False
    return True
