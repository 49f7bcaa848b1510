# shellcheck shell=bash
# Source this file: it makes sure libtorch (PyTorch 2.15.0 from PyPI, the version tch 0.27 binds)
# is installed in ./.venv and exports what torch-sys needs to build against it.
# Safe to source repeatedly; the first time on a fresh machine it downloads about 5 GB (~70 s).
_rt_root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
_rt_venv="${ROPETRICK_TORCH_VENV:-$_rt_root/.venv}"
if ! "$_rt_venv/bin/python" -c 'import torch, sys; sys.exit(0 if torch.__version__.startswith("2.15.0") else 1)' 2>/dev/null; then
    echo "ropetrick: installing torch==2.15.0 into $_rt_venv (first run only, ~5 GB)" >&2
    python3 -m venv "$_rt_venv"
    "$_rt_venv/bin/pip" install --quiet --disable-pip-version-check torch==2.15.0
fi
export VIRTUAL_ENV="$_rt_venv"
export PATH="$_rt_venv/bin:$PATH"
export LIBTORCH_USE_PYTORCH=1
unset _rt_root _rt_venv
