"""Rewrite .whl/metaworld-*.whl with its PNG textures shrunk to at most 16 px a side (37 MB -> ~3 MB).

For a remote machine that gets its packages as a folder of wheels (scripts/setup.sh --wheels DIR): the
textures are 34 MB of the 56 MB of wheels and play no part in physics or in state observations (every
texture of metaworld 3.0 is a single-file 2d / cube / skybox texture, so any image size compiles), so
shrinking them keeps the folder carried there small. Idempotent.
    usage: python tools/slim_metaworld_wheel.py [.whl]
"""

from __future__ import annotations

import io
import sys
import zipfile
from pathlib import Path

from PIL import Image

MAX_SIDE = 16


def shrink_png(data: bytes) -> bytes:
    img = Image.open(io.BytesIO(data))
    if max(img.size) <= MAX_SIDE:
        return data
    img.thumbnail((MAX_SIDE, MAX_SIDE))
    out = io.BytesIO()
    img.save(out, format="PNG")
    return out.getvalue()


def slim(wheel: Path) -> None:
    tmp = wheel.with_suffix(".tmp")
    with zipfile.ZipFile(wheel) as src, zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as dst:
        for info in src.infolist():
            data = src.read(info)
            if info.filename.endswith(".png"):
                data = shrink_png(data)
            dst.writestr(info, data, compress_type=zipfile.ZIP_DEFLATED)
    before, after = wheel.stat().st_size, tmp.stat().st_size
    tmp.replace(wheel)
    print(f"{wheel}: {before / 1e6:.1f} MB -> {after / 1e6:.1f} MB")


def main() -> int:
    folder = Path(sys.argv[1] if len(sys.argv) > 1 else ".whl")
    wheels = sorted(folder.glob("metaworld-*.whl"))
    if not wheels:
        print(
            f"no metaworld wheel in {folder}: download the wheels there first (pip download metaworld)", file=sys.stderr
        )
        return 1
    for wheel in wheels:
        slim(wheel)
    return 0


if __name__ == "__main__":
    sys.exit(main())
