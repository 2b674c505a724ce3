#!/usr/bin/env bash
# The whole gmmloco toolchain on tiny settings, from gen-dataset to execute (a smoke run, not a
# result: the models are trained for seconds). Usage: examples/pipeline.sh [WORK_DIR]
# Every step reads the previous step's artifact; `gmmloco info` shows what each one holds.
set -euo pipefail
work=${1:-$(mktemp -d /tmp/gmmloco-pipeline.XXXXXX)}
mkdir -p "$work"
cd "$(dirname "$0")/.."
if [ -z "${MENAGERIE_ROOT:-}" ] && [ -d ../shared/menagerie/unitree_go2 ]; then
  MENAGERIE_ROOT="$(cd ../shared/menagerie && pwd)"; export MENAGERIE_ROOT
fi
g() { python -m gmmloco_cli -q "$@"; }
set -x
# 1. reference motions from the Drake MPC stack: 3 trajectories of 4 s (two train, one valid)
g gen-dataset --out "$work/dataset.h5" -n 3 --duration 4 --workers 0 --force --json
g info "$work/dataset.h5" --kind dataset --json > /dev/null
# 2. the two VAEs the planner uses, and the tracking policy (seconds of training each)
g train-vae --model autoregressive --dataset "$work/dataset.h5" --out "$work/vae-ar.h5" \
  --epochs 1 --batch-size 32 --set eval.horizon_s=2 --set eval.num_trajectories=1 --set eval.prior_rollouts=4 \
  --set eval.slip_rollouts=8 --force --json
g train-vae --model spline --dataset "$work/dataset.h5" --out "$work/vae-spline.h5" \
  --iterations 5 --batch-size 4 --set train.slice_steps=60 --force --json
g train-policy --dataset "$work/dataset.h5" --out "$work/policy.h5" --timesteps 800 --num-envs 4 \
  --set ppo.batch_size=4 --set ppo.num_minibatches=2 --set ppo.unroll_length=10 --set ppo.eval_every=800 \
  --set ppo.num_eval_envs=4 --set network.value_hidden=[32,32] --force --json
g eval-policy --policy "$work/policy.h5" --dataset "$work/dataset.h5" --num 1 --json
# 3. plan a wall gap with each VAE (a few iterations), then track the AR plan open loop
g plan --scenario wall_gap --vae "$work/vae-ar.h5" --horizon 1 --iterations 3 --out "$work/plan-ar.h5" --plot "$work/plan-ar.png" --force --json
g plan --scenario wall_gap --vae "$work/vae-spline.h5" --horizon 1 --iterations 3 --out "$work/plan-spline.h5" --force --json
g execute --scenario wall_gap --plan "$work/plan-ar.h5" --policy "$work/policy.h5" --out "$work/rollout-open.h5" --force --json
# 4. closed-loop MPC through the slalom for 2 s (replanning every second, 7-step delay)
g execute --mpc --scenario slalom --vae "$work/vae-ar.h5" --policy "$work/policy.h5" --duration 2 --iterations 3 \
  --delay 7 --out "$work/rollout-mpc.h5" --force --json
g info "$work/rollout-mpc.h5" --kind rollout --json > /dev/null
set +x
echo "pipeline ok: artifacts in $work"
