#!/usr/bin/env bash
# One machine, the pip `mpich` wheel: one rank per core (CPU) or per GPU.
#   mpi/local.sh [CONFIG] [ensemble options...]       e.g. mpi/local.sh configs/x.toml --out results/x.h5
# NRANKS overrides the rank count.
set -euo pipefail
PY=${PYTHON:-python}
if [[ -z "${NRANKS:-}" ]]; then
    NGPU=$("$PY" -c "import warp as wp; wp.config.quiet = True; wp.init(); print(wp.get_cuda_device_count())" 2>/dev/null || echo 0)
    if [[ "$NGPU" -gt 0 ]]; then NRANKS=$NGPU; else NRANKS=$(nproc); fi
fi
VENV_LIB=$("$PY" -c "import sys; print(sys.prefix)")/lib
export LD_LIBRARY_PATH="$VENV_LIB${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}"
MPIRUN=${MPIRUN:-$(dirname "$(command -v "$PY")")/mpirun}
[[ -x "$MPIRUN" ]] || MPIRUN=mpirun
exec "$MPIRUN" -n "$NRANKS" "$PY" -m warpgran.ensemble "$@"
