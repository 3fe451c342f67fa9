"""Slim the wheels in a folder for a remote machine: metaworld's PNG textures shrunk to at most 16 px a side,
and the test models bundled in mujoco-mjx's wheel dropped.

For a remote machine that gets its packages as a folder of wheels (scripts/setup.sh --wheels DIR), everything in
that folder is carried with every call, beside the caches and runs a call needs. metaworld's textures play no part
in physics or in state observations (every texture of metaworld 3.0 is a single-file 2d / cube / skybox texture, so
any image size compiles); mujoco/mjx/test_data holds only the models of MJX's own tests. Idempotent.
    usage: python tools/slim_wheels.py [.whl]
"""

from __future__ import annotations

import io
import struct
import sys
import zipfile
from pathlib import Path

MAX_SIDE = 16


def png_size(data: bytes) -> tuple[int, int]:
    """Width and height from a PNG's IHDR chunk, which follows the 8-byte signature."""
    return struct.unpack(">II", data[16:24])


def shrink_png(data: bytes) -> bytes:
    if max(png_size(data)) <= MAX_SIDE:
        return data
    from PIL import Image  # only a wheel that still has full-size textures needs it

    img = Image.open(io.BytesIO(data))
    img.thumbnail((MAX_SIDE, MAX_SIDE))
    out = io.BytesIO()
    img.save(out, format="PNG")
    return out.getvalue()


MJX_TEST_DATA = "mujoco/mjx/test_data/"


def slimmed(filename: str, data: bytes) -> bytes | None:
    """A wheel member's slimmed bytes, or None to drop it (RECORD loses its line too)."""
    if filename.startswith(MJX_TEST_DATA):
        return None
    if filename.endswith(".dist-info/RECORD"):
        lines = data.decode().splitlines(keepends=True)
        return "".join(line for line in lines if not line.startswith(MJX_TEST_DATA)).encode()
    if filename.startswith("metaworld/") and filename.endswith(".png"):
        return shrink_png(data)
    return data


def slim(wheel: Path) -> None:
    tmp = wheel.with_suffix(".tmp")
    with zipfile.ZipFile(wheel) as src, zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as dst:
        for info in src.infolist():
            data = slimmed(info.filename, src.read(info))
            if data is not None:
                dst.writestr(info, data, compress_type=zipfile.ZIP_DEFLATED)
    before, after = wheel.stat().st_size, tmp.stat().st_size
    tmp.replace(wheel)
    print(f"{wheel}: {before / 1e6:.1f} MB -> {after / 1e6:.1f} MB")


def main() -> int:
    folder = Path(sys.argv[1] if len(sys.argv) > 1 else ".whl")
    wheels = sorted(folder.glob("metaworld-*.whl")) + sorted(folder.glob("mujoco_mjx-*.whl"))
    if not wheels:
        print(
            f"no metaworld or mujoco_mjx wheel in {folder}: download the wheels there first "
            "(pip download metaworld mujoco-mjx)",
            file=sys.stderr,
        )
        return 1
    for wheel in wheels:
        slim(wheel)
    return 0


if __name__ == "__main__":
    sys.exit(main())
