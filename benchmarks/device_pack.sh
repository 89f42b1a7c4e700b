#!/usr/bin/env bash
# Packs every package asmwarp needs on the GPU machine of the device tool (Python 3.12, numpy and
# scipy installed, no package registry) into as few device calls as it can. Usage, from anywhere in
# the checkout:
#   bash benchmarks/device_pack.sh          (writes .devpk1, .devpk2, ... and prints their count)
# Why not ../shared/tools/device/prepare-wheels.sh alone: it carries warp-lang, usd-core and trimesh
# only, but `import asmwarp` also needs python-fcl, manifold3d, rtree and the rest of
# pyproject.toml's dependencies; and its four calls lose the machine whenever it is taken back
# between them. Here the wheels are extracted and sent as one xz stream (119 MB for warp-lang
# 1.20.1 and 16 other wheels, against 182 MB of wheels), in pieces of PIECE_BYTES (default: the
# 64 MiB a call carries, less the project's tracked files and 1 MB): two calls, or three. The last
# piece also holds a Warp kernel cache with every asmwarp CUDA kernel compiled for sm_90 (H100,
# H200) by benchmarks/precompile_cuda.py, so the GPU loads them instead of compiling.
# WARP_VERSION (default: the warp-lang installed here) picks warp-lang; DEVICE_PACKAGES overrides
# the other packages; DEVICE_SKIP names the wheels left out because the device image has them
# (KINDS.md's package list).
# On the device machine, one warm machine, calls back to back with nothing in between:
#   calls 1..N-1:  mkdir -p /tmp/dw && cp .devpkK/* /tmp/dw/                      carry [".devpkK"]
#   call N:        bash .devpkN/unpack.sh && export PYTHONPATH=/tmp/site WARP_CACHE_PATH=/tmp/wc && ...
#                  carry [".devpkN"]
# unpack.sh extracts into /tmp/site with Python's own lzma (no xz binary needed there), installs
# the project into it, as the device README's install.sh does, and puts the kernel cache in /tmp/wc.
set -euo pipefail
root=$(git rev-parse --show-toplevel)
cd "$root"
# a call carries 64 MiB: the working tree (tracked files), a margin, and one piece
# (the tree's size on disk, in whole blocks, as the device tool counts it: a piece sized by the
# tracked files' bytes alone was refused)
tree=$(git ls-files -z | xargs -0 du -c --block-size=1 | tail -1 | cut -f1)
piece=${PIECE_BYTES:-$((64 * 1024 * 1024 - tree - 1000000))}
here=$(python3 -c 'import importlib.metadata as m; print(m.version("warp-lang"))' 2>/dev/null || true)
warp=${WARP_VERSION:-$here}
[ -n "$warp" ] || { echo "no warp-lang installed for python3 here: set WARP_VERSION (for example 1.20.1)" >&2; exit 2; }
# pyproject.toml's runtime dependencies, less those the device image has (numpy, scipy, pillow,
# tqdm, charset-normalizer; pytest for the CUDA tests too), usd-core (imported only by USD export
# and import, which no GPU stage runs) and matplotlib (`asmwarp report`'s plots); jsonschema for
# the CUDA tests; and the build backend that installs the project (its PEP 639 license field
# needs setuptools >= 77, newer than some images').
packages=${DEVICE_PACKAGES:-"trimesh rtree python-fcl libigl ompl manifold3d embreex jsonschema setuptools>=77 wheel"}
skip=${DEVICE_SKIP:-"numpy scipy pillow pytest tqdm charset-normalizer"}
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
# shellcheck disable=SC2086  # word splitting of the package list is intended
python3 -m pip download -q --only-binary=:all: --python-version 3.12 --implementation cp \
  --platform manylinux_2_28_x86_64 --platform manylinux_2_27_x86_64 --platform manylinux_2_17_x86_64 \
  --platform manylinux2014_x86_64 -d "$tmp/wheels" "warp-lang==$warp" $packages
for name in $skip; do rm -f "$tmp/wheels/${name}"-*.whl; done
python3 -c 'import sys, zipfile; [zipfile.ZipFile(w).extractall(sys.argv[1]) for w in sys.argv[2:]]' "$tmp/site" "$tmp"/wheels/*.whl
tar cf - -C "$tmp" site | xz -T0 -9 | split -b "$piece" -d - "$tmp/site.tar.xz."
rm -rf .devpk[0-9]*
n=0
for p in "$tmp"/site.tar.xz.*; do
  n=$((n + 1))
  mkdir ".devpk$n"
  mv "$p" ".devpk$n/"
  exclude=$(git rev-parse --git-path info/exclude)  # a fresh clone may have no info/ folder
  mkdir -p "$(dirname "$exclude")"
  grep -qx "/.devpk$n/" "$exclude" 2>/dev/null || echo "/.devpk$n/" >> "$exclude"
done
echo "$n" > ".devpk$n/piece-count"
# the kernel cache, when the warp-lang here is the one sent (a cache serves only its own version)
if [ "$here" = "$warp" ]; then
  WARP_CACHE_PATH="$tmp/wc" python3 benchmarks/precompile_cuda.py | tail -1
  tar czf ".devpk$n/kernels.tgz" -C "$tmp/wc" .
else
  echo "no kernel cache: warp-lang here is '${here:-none}', not $warp; the GPU compiles the kernels"
fi
cat > ".devpk$n/unpack.sh" <<'EOF'
#!/usr/bin/env bash
# Runs ON the device machine in the last call, from the project root (see benchmarks/device_pack.sh).
set -euo pipefail
mkdir -p /tmp/dw
cp .devpk*/* /tmp/dw/
want=$(cat /tmp/dw/piece-count)
have=$(ls /tmp/dw/site.tar.xz.* | wc -l)
[ "$have" = "$want" ] || { echo "only $have of $want pieces in /tmp/dw: the machine went cold between calls; start again from call 1" >&2; exit 3; }
cat /tmp/dw/site.tar.xz.* | python3 -c 'import sys, tarfile; tarfile.open(fileobj=sys.stdin.buffer, mode="r|xz").extractall("/tmp", filter="data")'
if [ -f /tmp/dw/kernels.tgz ]; then mkdir -p /tmp/wc && tar xzf /tmp/dw/kernels.tgz -C /tmp/wc; fi
PYTHONPATH=/tmp/site python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --no-build-isolation --upgrade --target /tmp/site . \
  && echo "installed $(basename "$PWD") into /tmp/site"
EOF
chmod +x ".devpk$n/unpack.sh"
du -sh .devpk[0-9]*
echo "$n device call(s) for $(ls "$tmp/wheels" | wc -l) wheels: $(ls "$tmp/wheels" | sed 's/-[0-9].*//' | tr '\n' ' ')"
