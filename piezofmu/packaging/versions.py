"""One rule for "this version of a file", shared by the per-process caches of FMU files
(their checks, digests, extractions and model descriptions) and of the FMU sources' hash.

A version is (device, inode, size, mtime, ctime). mtime alone is not enough: a copy that
keeps times, or ``os.utime``, sets it back, and a rewrite in place keeps the inode and may
keep the size; ctime cannot be set and changes with every write, rename or ``utime``. A
file changed in the last ``SETTLED_S`` seconds may change again within the file system's
timestamp granularity without a new ctime, so what is found for such a version is not
kept (``settled``); a content digest (``file_digest``) then reads the file every time.
"""
import hashlib
import os
import time

#: s: a version this old (by ctime) cannot change again without a new ctime
SETTLED_S = 2.0

_digests: dict = {}         # version -> SHA-256 hex of the content, in this process


def file_version(path) -> tuple:
    """(device, inode, size, mtime_ns, ctime_ns) of the file (OSError if it is missing)."""
    stat = os.stat(path)
    return stat.st_dev, stat.st_ino, stat.st_size, stat.st_mtime_ns, stat.st_ctime_ns


def settled(version: tuple) -> bool:
    """May a cache keep what it found for this version (changed over SETTLED_S ago)?"""
    return time.time() - version[4] * 1e-9 > SETTLED_S


def file_digest(path) -> str:
    """SHA-256 (hex) of the file's content: read once per settled version and process."""
    return known_digest(path) or file_content(path)[1]


def known_digest(path) -> str | None:
    """The digest kept for the file's current version, None if it is not known yet."""
    return _digests.get(file_version(path))


def file_content(path) -> tuple:
    """(the file's bytes, their SHA-256 hex), the digest kept for a settled version."""
    version = file_version(path)
    with open(path, "rb") as handle:
        content = handle.read()
    digest = hashlib.sha256(content).hexdigest()
    if settled(version):
        _digests[version] = digest
    return content, digest
