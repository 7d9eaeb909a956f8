"""SHA-256 manifests of exported weights: a truncated or altered file is found at load
time, before it can make a wrong planner.

``<weights>/SHA256SUMS`` lists, in ``sha256sum``'s format (``cd weights/house64 &&
sha256sum -c SHA256SUMS`` checks it too), every file the loaders read: ``config.json``
and each file in the model folders (``cae/``, ``view/``, ``vin/``, ...). The run's
records beside them (``metrics.jsonl``, curves, ``batch_stats.json``) are not read by a
planner and are left out. Written by ``checkpoint.write_export``; for weights exported
before manifests existed, and known to be intact::

    python -m wpn_jax.checksums weights/NAME [...]          # write SHA256SUMS
    python -m wpn_jax.checksums --check weights/NAME [...]  # verify
"""

from __future__ import annotations

import argparse
import hashlib
import re
import sys
from pathlib import Path

from wpn_jax.atomic import write_text_atomic

MANIFEST = "SHA256SUMS"
CONFIG = "config.json"
LINE = re.compile(r"^([0-9a-f]{64}) [ *](.+)$")


def sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        while chunk := f.read(1 << 20):
            digest.update(chunk)
    return digest.hexdigest()


def weight_files(directory: Path) -> list[str]:
    """The files of exported weights ``directory`` that loaders read, relative, sorted."""
    directory = Path(directory)
    found = [CONFIG] if (directory / CONFIG).is_file() else []
    for model in sorted(p for p in directory.iterdir() if p.is_dir()):
        found += sorted(p.relative_to(directory).as_posix() for p in model.rglob("*")
                        if p.is_file())
    return found


def write_manifest(directory) -> Path:
    """Write ``directory / SHA256SUMS`` for the weight files there now."""
    directory = Path(directory)
    lines = [f"{sha256(directory / name)}  {name}\n" for name in weight_files(directory)]
    write_text_atomic(directory / MANIFEST, "".join(lines))
    return directory / MANIFEST


def problems(directory) -> list[str]:
    """What is wrong with exported weights ``directory`` against its manifest, each naming
    a file: missing, altered or truncated, not listed; empty when all is well."""
    directory = Path(directory)
    manifest = directory / MANIFEST
    try:
        text = manifest.read_text()
    except OSError as err:
        return [f"{manifest}: cannot be read ({err.strerror or err}), so these weights cannot "
                f"be checked: export them again (python train.py --export) or, if you know "
                f"them to be intact, write it: python -m wpn_jax.checksums {directory}"]
    listed, found = {}, []
    for number, line in enumerate(text.splitlines(), 1):
        match = LINE.match(line)
        if match is None or ".." in Path(match[2]).parts or Path(match[2]).is_absolute():
            found.append(f"{manifest}, line {number}: not '<sha256>  <file>': {line[:80]!r}")
        else:
            listed[match[2]] = match[1]
    for name, expected in listed.items():
        path = directory / name
        if not path.is_file():
            found.append(f"{path}: missing (listed in {MANIFEST})")
        elif sha256(path) != expected:
            found.append(f"{path}: altered or truncated ({path.stat().st_size} bytes; "
                         f"its SHA-256 is not the one in {MANIFEST})")
    found += [f"{directory / name}: not listed in {MANIFEST} (a file from another export?)"
              for name in weight_files(directory) if name not in listed]
    return found


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="python -m wpn_jax.checksums",
                                     description="Write or check the SHA256SUMS of "
                                                 "exported weights.")
    parser.add_argument("directories", nargs="+", type=Path)
    parser.add_argument("--check", action="store_true", help="verify instead of writing")
    args = parser.parse_args(argv)
    status = 0
    for directory in args.directories:
        if args.check:
            found = problems(directory)
            for problem in found:
                print(problem, file=sys.stderr)
            print(f"{directory}: {'damaged' if found else 'intact'}")
            status = status or (1 if found else 0)
        else:
            print(f"wrote {write_manifest(directory)}")
    return status


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
