#!/usr/bin/env bash
# The speed benchmarks on a CUDA GPU against the same machine's CPU, in one run (issue 32).
#
#   bash benchmarks/gpu.sh --download      # here, with a package registry: fills .whl/
#   bash benchmarks/gpu.sh [OUT]           # on the GPU machine, from the repository root
#   DEVICES=cpu bash benchmarks/gpu.sh /tmp/gpu-dry   # the same script on the CPU alone
#
# --download saves the wheels a CUDA image with PyTorch may lack (gymnasium, its
# farama-notifications, cma, stable-baselines3: pure Python) and NumPy 2.3 for CPython 3.12
# (scikit-learn's HDBSCAN, with the epsilon this scenario uses, crashes on NumPy >= 2.4:
# scikit-learn #33219) into .whl/, which .gitignore names. The run installs from .whl/ what
# the interpreter lacks into /tmp/site (no registry needed), puts the repository and it on
# PYTHONPATH, and writes to OUT (default $OUT, else benchmarks/results/gpu):
#   versions.txt           torch, CUDA, the card (nvidia-smi)
#   device_check.txt       the same episodes and optimiser on the CPU and the GPU: PASS/FAIL
#   env_<dev>.txt          bench_env.py: env-steps/s at B = 1 and 256, with re-clustering
#   sac_<dev>.json/.txt    bench_sac.py --sizes current: our update, with the slot-model loss,
#                          and Stable-Baselines3's where it imports
#   optimise_<dev>.txt     bench_optimise.py: seconds a slot of the per-slot optimisers
#   train_<dev>/           two epochs of `maisac train --profile quick`: the first plays both
#                          epochs' 8 episodes at once (its wave), the second updates 200 times
#                          (metrics.csv: their seconds)
# Each device's rows come from the same run on the same machine, so they compare. Each step
# is cut at its own time limit; allow about 9 minutes in all (the CPU half took 3 on 2 slow
# cores). Where the GPU machine gets a copy of the repository without its ignored files, send
# .whl/ along; where it hands back only a few files, bundle them:
#   bash benchmarks/gpu.sh /tmp/gpu; tar czf gpu.tgz --exclude=checkpoint.pt -C /tmp gpu
set -uo pipefail
cd "$(dirname "$0")/.."

if [[ "${1:-}" == "--download" ]]; then
  set -e
  python -m pip download --no-deps --only-binary=:all: -d .whl \
    gymnasium==1.4.0 farama-notifications==0.0.6 cma==4.6.0 stable-baselines3==2.9.2
  python -m pip download --no-deps --only-binary=:all: -d .whl --python-version 3.12 \
    --implementation cp --platform manylinux_2_28_x86_64 --platform manylinux_2_17_x86_64 \
    --platform manylinux2014_x86_64 numpy==2.3.5
  du -sh .whl
  exit 0
fi

out=${1:-${OUT:-benchmarks/results/gpu}}
mkdir -p "$out"
export PYTHONUNBUFFERED=1
# what this interpreter lacks, from .whl/ (a NumPy of 2.4 or later is replaced)
need=()
has() { python -c "$1" 2> /dev/null; }
has "import gymnasium" || need+=(.whl/gymnasium-*.whl .whl/farama_notifications-*.whl)
has "import cma" || need+=(.whl/cma-*.whl)
has "import stable_baselines3" || need+=(.whl/stable_baselines3-*.whl)
has "import numpy, sys; sys.exit(tuple(map(int, numpy.__version__.split('.')[:2])) >= (2, 4))" \
  || need+=(.whl/numpy-*.whl)
wheels=()
for w in "${need[@]}"; do [[ -f "$w" ]] && wheels+=("$w"); done
if (( ${#wheels[@]} )); then
  echo "installing into /tmp/site: ${wheels[*]}"
  python -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --upgrade \
    --target /tmp/site "${wheels[@]}" || exit 1
  export PYTHONPATH="$PWD:/tmp/site${PYTHONPATH:+:$PYTHONPATH}"
else
  export PYTHONPATH="$PWD${PYTHONPATH:+:$PYTHONPATH}"
fi
devices=${DEVICES:-"cuda cpu"}

{
  date -u
  python -c "import torch, numpy, sklearn; print('torch', torch.__version__, 'cuda',
torch.version.cuda, 'available', torch.cuda.is_available(), 'numpy', numpy.__version__,
'sklearn', sklearn.__version__)"
  command -v nvidia-smi > /dev/null && nvidia-smi --query-gpu=name,memory.total,driver_version \
    --format=csv
  nproc
} 2>&1 | tee "$out/versions.txt"

step() {  # step NAME LIMIT_S COMMAND...: run it, cut at LIMIT_S, its output into OUT/NAME.txt
  local name=$1 limit=$2
  shift 2
  echo "== $name: $*"
  local t0=$SECONDS
  timeout "$limit" "$@" 2>&1 | tee "$out/$name.txt"
  echo "== $name: exit ${PIPESTATUS[0]} after $((SECONDS - t0)) s"
}

sb3=""
python -c "import stable_baselines3" 2> /dev/null || sb3="--no-sb3"
for dev in $devices; do
  if [[ "$dev" != cpu ]]; then
    step device_check 120 python benchmarks/device_check.py --device "$dev"
  fi
  step "env_$dev" 150 python benchmarks/bench_env.py --device "$dev" --steps 10 \
    --batches 1 256 --recluster 10
  step "sac_$dev" 120 python benchmarks/bench_sac.py --sizes current --threads 1 --rounds 3 \
    --updates 20 --fill 1000 --device "$dev" $sb3 --out "$out/sac_$dev.json"
  step "optimise_$dev" 120 python benchmarks/bench_optimise.py --antennas 4 --slots 1 \
    --device "$dev"
  rm -rf "$out/train_$dev"
  step "train_$dev" 180 python -m maisac.cli train --profile quick --epochs 2 --eval-every 0 \
    --device "$dev" --out "$out/train_$dev" --quiet
  python - "$out/train_$dev/metrics.csv" << 'EOF' 2>&1 | tee -a "$out/train_$dev.txt"
import csv, sys
for row in csv.DictReader(open(sys.argv[1])):
    print({k: row[k] for k in ("epoch", "episodes", "updates", "collect_s", "update_s")})
EOF
done
