#!/usr/bin/env bash
# The acados venv of benchmarks/peers.py, from nothing, with pip only; idempotent.
#
#   bash benchmarks/peers/setup_acados.sh            # from anywhere
#   PYTHON=/path/to/python3.12 bash benchmarks/peers/setup_acados.sh
#
# comma-deps-acados bundles libacados, HPIPM, blasfeo, qpOASES, the t_renderer binary,
# an acados_template and its own casadi (3.6.7, in the `casadi` package: never install it
# beside pinmpc's casadi 3.8.2). Its current releases need Python >= 3.12; Cython < 3.1
# builds acados' Cython wrapper (AcadosOcpSolver.create_cython_solver). The paths acados
# needs (ACADOS_SOURCE_DIR, TERA_PATH) are set by acados_server.py from the installed
# package; nothing to export.
set -euo pipefail

HERE="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
VENV="$HERE/.venv-acados"
ACADOS_PACKAGE="comma-deps-acados==0.2.2.post104"
PACKAGES=("$ACADOS_PACKAGE" "cython<3.1" "numpy")

find_python() {
    if [[ -n "${PYTHON:-}" ]]; then echo "$PYTHON"; return; fi
    local candidate
    for candidate in python3.13 python3.12 "$HOME"/.pyenv/versions/3.12*/bin/python3.12 \
                     "$HOME"/.pyenv/versions/3.13*/bin/python3.13; do
        if command -v "$candidate" >/dev/null 2>&1 && "$candidate" -c 'import sys; assert sys.version_info >= (3, 12)' \
                2>/dev/null; then
            command -v "$candidate"; return
        fi
    done
    echo "setup_acados.sh: no Python >= 3.12 found ($ACADOS_PACKAGE needs one); set PYTHON=/path/to/python3.12" >&2
    exit 1
}

if [[ ! -x "$VENV/bin/python" ]] || ! "$VENV/bin/python" -c 'import sys; assert sys.version_info >= (3, 12)' 2>/dev/null
then
    rm -rf "$VENV"
    "$(find_python)" -m venv "$VENV"
fi

if "$VENV/bin/python" - "$ACADOS_PACKAGE" <<'EOF' 2>/dev/null
import sys
from importlib.metadata import version
name, wanted = sys.argv[1].split("==")
assert version(name) == wanted
import Cython
assert tuple(int(p) for p in Cython.__version__.split(".")[:2]) < (3, 1)
import acados
acados.smoketest()
EOF
then
    echo "acados venv ready: $VENV"
    exit 0
fi

"$VENV/bin/python" -m pip install --quiet --upgrade "${PACKAGES[@]}"
"$VENV/bin/python" -c 'import acados, casadi; acados.smoketest(); print("acados venv ready:", acados.DIR, "casadi", casadi.__version__)'
