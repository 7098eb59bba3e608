"""Make pip-installed ament_python packages visible to ``ros2 run`` and ament lookups.

``pip install -e`` installs no data_files and puts console scripts in ``<prefix>/bin``,
while ``ros2 run`` looks for ``share/ament_index/resource_index/packages/<pkg>``,
``share/<pkg>/package.xml`` and executables in ``lib/<pkg>/``. This script writes that
layout under the venv prefix (``colcon build`` does the same on a full ROS install).

Usage: python tools/install_ament_index.py --prefix .venv PKG [PKG ...]
"""
from __future__ import annotations

import argparse
import importlib.metadata
import os
import shutil
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def install(prefix: Path, package: str) -> list[str]:
    """Write the ament index marker, package.xml and lib/<pkg>/ executables; return exe names."""
    src = ROOT / 'src' / package
    marker_dir = prefix / 'share' / 'ament_index' / 'resource_index' / 'packages'
    marker_dir.mkdir(parents=True, exist_ok=True)
    (marker_dir / package).write_text('')
    share = prefix / 'share' / package
    share.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(src / 'package.xml', share / 'package.xml')
    launch_dir = src / 'launch'                  # ros2 launch PKG FILE looks in share/<pkg>/launch
    if launch_dir.is_dir():
        (share / 'launch').mkdir(exist_ok=True)
        for launch_file in launch_dir.glob('*.launch.py'):
            shutil.copyfile(launch_file, share / 'launch' / launch_file.name)
    lib = prefix / 'lib' / package
    lib.mkdir(parents=True, exist_ok=True)
    names = []
    dist = importlib.metadata.distribution(package)
    for ep in dist.entry_points:
        if ep.group != 'console_scripts':
            continue
        module, _, func = ep.value.partition(':')
        exe = lib / ep.name
        exe.write_text(
            f'#!{prefix.resolve() / "bin" / "python"}\n'
            f'import sys\nfrom {module} import {func}\nsys.exit({func}())\n')
        os.chmod(exe, 0o755)
        names.append(ep.name)
    return names


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--prefix', type=Path, required=True, help='venv prefix, e.g. .venv')
    parser.add_argument('packages', nargs='+')
    args = parser.parse_args(argv)
    for package in args.packages:
        install(args.prefix, package)
    return 0


if __name__ == '__main__':
    sys.exit(main())
