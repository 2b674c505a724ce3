#!/usr/bin/env bash
# The wheel set of bench/gpu_session.sh (and gpu_eval.sh), small enough to travel with the tracked files
# (64 MiB in all; the tracked files are about 48 MiB): mujoco, mujoco-core, glfw, brax, jaxopt, ml-collections,
# trimesh, and mujoco-mjx without its test_data (6.5 MB of test models). The GPU image has flax, optax, orbax,
# h5py, typer, rich and yaml. Also packs the Go2 model (.go2/go2.tar.xz). Run from the project root:
#   bash bench/gpu_wheels.sh        # then carry [".whl", ".go2"]
set -euo pipefail
cd "$(git rev-parse --show-toplevel)"
for d in /.whl/ /.go2/; do grep -qx "$d" .git/info/exclude 2>/dev/null || echo "$d" >> .git/info/exclude; done
rm -rf .whl && mkdir -p .whl .go2
for p in mujoco mujoco-core glfw mujoco-mjx brax jaxopt ml-collections trimesh; do
  pin=$(grep -i -m1 "^$p==" constraints.txt || echo "$p")  # the lock's version, as the CPU runs use
  python3 -m pip download -q --no-deps --only-binary=:all: --python-version 3.12 --implementation cp \
    --platform manylinux_2_28_x86_64 --platform manylinux_2_27_x86_64 --platform manylinux_2_17_x86_64 \
    --platform manylinux2014_x86_64 --platform manylinux1_x86_64 -d .whl "$pin" 2>&1 | grep -v -i warning || true
done
python3 - <<'EOF'
import glob, os, zipfile
for src in glob.glob(".whl/mujoco_mjx-*.whl"):
    tmp = src + ".tmp"
    with zipfile.ZipFile(src) as zi, zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zo:
        for info in zi.infolist():
            if "/test_data/" in info.filename:
                continue
            data = zi.read(info.filename)
            if info.filename.endswith(".dist-info/RECORD"):
                data = b"\n".join(line for line in data.split(b"\n") if b"/test_data/" not in line)
            zo.writestr(info, data)
    os.replace(tmp, src)
EOF
[ -d ../shared/menagerie/unitree_go2 ] && tar -cJf .go2/go2.tar.xz -C ../shared/menagerie unitree_go2
du -sh .whl .go2
