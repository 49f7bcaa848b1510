# shellcheck shell=bash
# Source this file: it makes sure libtorch (PyTorch 2.15.0 from PyPI, the version tch 0.27 binds)
# is installed in ./.venv and exports what torch-sys needs to build against it.
# Safe to source repeatedly; the first time on a fresh machine it downloads about 5 GB (~70 s).
_rt_root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
_rt_venv="${ROPETRICK_TORCH_VENV:-$_rt_root/.venv}"
if ! "$_rt_venv/bin/python" -c 'import torch, sys; sys.exit(0 if torch.__version__.startswith("2.15.0") else 1)' 2>/dev/null; then
    echo "ropetrick: installing torch==2.15.0 into $_rt_venv (first run only, ~5 GB)" >&2
    # torch and its CUDA libraries unpack to about 5.3 GB; say so plainly rather than let pip
    # fail half-way with "No space left on device" (a CI run did).
    _rt_free_kb=$(df -Pk "$(dirname "$_rt_venv")" | awk 'NR == 2 {print $4}')
    if [ "${_rt_free_kb:-0}" -lt $((7 * 1024 * 1024)) ]; then
        echo "ropetrick: torch needs about 7 GB free beside $_rt_venv; $((${_rt_free_kb:-0} / 1024)) MB are free" >&2
        return 1 2>/dev/null || exit 1
    fi
    python3 -m venv "$_rt_venv"
    # no wheel cache: it would hold a second copy of the download on the same disk
    "$_rt_venv/bin/pip" install --quiet --disable-pip-version-check --no-cache-dir torch==2.15.0
fi
export VIRTUAL_ENV="$_rt_venv"
export PATH="$_rt_venv/bin:$PATH"
export LIBTORCH_USE_PYTORCH=1
unset _rt_root _rt_venv _rt_free_kb
