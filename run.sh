#!/usr/bin/env bash
# One entry point for users and CI. It installs what is missing (Debian packages for headless
# EGL rendering and open3d, a virtual environment with environment.txt and the package), is
# quick when all is there, then runs:
#   bash run.sh             the main job: the bundled sample dive, end to end
#   bash run.sh test        the tests (as root: with a one-node SLURM cluster), snakemake --lint,
#                           snakefmt and ruff
#   bash run.sh CMD ...     any command inside the environment (e.g. snakemake -n)
#   bash run.sh --gpu ...   the same in the GPU environment (.venv-gpu): environment.txt with
#                           environment-gpu.txt's CUDA builds in place (pycolmap-cuda12)
set -euo pipefail
cd "$(dirname "$0")"

GPU=0
if [ "${1:-}" = --gpu ]; then
    GPU=1
    shift
fi
if [ "$GPU" = 1 ]; then VENV=${POSEIDON_VENV:-.venv-gpu}; else VENV=${POSEIDON_VENV:-.venv}; fi
case "$VENV" in /*) ;; *) VENV="$PWD/$VENV" ;; esac
APT_PACKAGES=(libegl1 libgl1 libegl-mesa0 libgl1-mesa-dri libusb-1.0-0 libgomp1)
# The tests also start a one-node SLURM cluster (tests/slurm_cluster.py) and open the HTML map
# and the 3D scenes in headless Chromium with no network (tests/test_map_browser.py, test_scene.py;
# libjs-three gives the scene test three.js's glTF loader).
TEST_APT_PACKAGES=(slurmctld slurmd slurm-client munge chromium-headless-shell libjs-three)

ensure_system() {
    local missing=() p
    for p in "${APT_PACKAGES[@]}" "$@"; do
        dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "ok installed" || missing+=("$p")
    done
    if ! command -v python3 >/dev/null; then missing+=(python3 python3-venv python3-pip); fi
    if command -v python3 >/dev/null && ! python3 -c "import venv, ensurepip" 2>/dev/null; then
        missing+=(python3-venv)
    fi
    if [ ${#missing[@]} -gt 0 ]; then
        echo "run.sh: installing Debian packages: ${missing[*]}" >&2
        apt-get update -qq
        DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${missing[@]}"
    fi
}

# The requirements of the environment: environment.txt, or for --gpu the same with every package
# that environment-gpu.txt replaces (pycolmap by pycolmap-cuda12: one module, two wheels that
# must not both be installed) taken out and environment-gpu.txt added.
requirements() {
    if [ "$GPU" = 1 ]; then
        grep -v -E '^pycolmap==' environment.txt
        cat environment-gpu.txt
    else
        cat environment.txt
    fi
}

ensure_venv() {
    local want have=""
    want=$( (requirements; cat pyproject.toml) | sha256sum | cut -d' ' -f1)
    [ -f "$VENV/.poseidon-installed" ] && have=$(cat "$VENV/.poseidon-installed")
    if [ "$want" != "$have" ]; then
        echo "run.sh: installing the Python environment in $VENV" >&2
        [ -x "$VENV/bin/python" ] || python3 -m venv "$VENV"
        requirements > "$VENV/requirements.txt"
        "$VENV/bin/pip" install -q -r "$VENV/requirements.txt"
        "$VENV/bin/pip" install -q --no-deps -e .
        echo "$want" > "$VENV/.poseidon-installed"
    fi
}

if [ "${1:-run}" = test ] && [ "$(id -u)" = 0 ]; then
    ensure_system "${TEST_APT_PACKAGES[@]}"
else
    ensure_system
fi
ensure_venv
export PATH="$VENV/bin:$PATH"
export PYOPENGL_PLATFORM=egl

case "${1:-run}" in
    run)
        snakemake --cores 2
        ;;
    test)
        shift
        pytest -q "$@"
        snakemake --lint
        snakefmt --check Snakefile workflow/rules
        ruff check .
        ruff format --check .
        ;;
    *)
        exec "$@"
        ;;
esac
