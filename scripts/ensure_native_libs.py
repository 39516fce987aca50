"""Make open3d importable on machines without the system libusb (open3d-cpu links libusb-1.0.so.0).

Called by `make venv`. Where the library is missing, it installs the `libusb-package` wheel (which ships the
shared library) and links it beside libOpen3D.so, whose RUNPATH includes $ORIGIN; no root, no apt needed.
"""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path


def open3d_imports() -> tuple[bool, str]:
    proc = subprocess.run([sys.executable, "-c", "import open3d"], capture_output=True, text=True, check=False)
    return proc.returncode == 0, proc.stderr.strip().splitlines()[-1] if proc.stderr.strip() else ""


def main() -> int:
    ok, error = open3d_imports()
    if ok:
        return 0
    if "libusb" not in error:
        print(f"open3d does not import: {error}", file=sys.stderr)
        return 1
    pip = subprocess.run(
        [sys.executable, "-m", "pip", "install", "-q", "--disable-pip-version-check", "libusb-package"],
        capture_output=True, text=True, check=False,
    )
    if pip.returncode != 0:
        print(f"pip install libusb-package failed:\n{pip.stderr}", file=sys.stderr)
        return 1
    package = importlib.util.find_spec("libusb_package")
    open3d = importlib.util.find_spec("open3d")
    if package is None or package.origin is None or open3d is None or open3d.origin is None:
        print("libusb-package or open3d not found after install", file=sys.stderr)
        return 1
    library = next(Path(package.origin).parent.glob("libusb-1.0.so*"))
    target = Path(open3d.origin).parent / "libusb-1.0.so.0"
    target.unlink(missing_ok=True)
    target.symlink_to(library)
    ok, error = open3d_imports()
    if not ok:
        print(f"open3d still does not import: {error}", file=sys.stderr)
        return 1
    print(f"linked {library} for open3d")
    return 0


if __name__ == "__main__":
    sys.exit(main())
