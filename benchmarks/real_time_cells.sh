#!/usr/bin/env bash
# Run a real-time cell one run at a time from a worktree pinned at a commit, committing each run's JSON into the main
# checkout as it completes (a refused run is committed too, then run once more).
#   bash benchmarks/real_time_cells.sh <worktree> <main checkout> <task> <minutes> "<seeds>" "<methods>" [profile] [python] \
#       [real_time.py arguments...]
# RESULTS (default benchmarks/results/real_time) is the folder the cell's <task>_<profile> folder goes into.
set -uo pipefail
tree=$1; main=$2; task=$3; minutes=$4; seeds=$5; methods=$6; profile=${7:-unskilled}; python=${8:-python}
extra=("${@:9}")
out=${RESULTS:-benchmarks/results/real_time}/${task}_${profile}
cd "$tree"
export PYTHONPATH="$tree:$tree/envs" MUJOCO_GL=egl
for seed in $seeds; do
  for method in $methods; do
    name=${method}__${task}__${profile}__${seed}
    for attempt in 1 2; do
      "$python" benchmarks/real_time.py --method "$method" --task "$task" --profile "$profile" --seed "$seed" \
        --minutes "$minutes" --output "$out" "${extra[@]}" 2>&1 | grep -v -i adroit | tail -2
      [ -f "$out/$name.json" ] || { sleep 30; continue; }
      mkdir -p "$main/$out"
      counted=$("$python" -c "import json,sys; print(json.load(open(sys.argv[1]))['counted'])" "$out/$name.json")
      if [ "$counted" = "True" ]; then
        cp "$out/$name.json" "$main/$out/"
      else
        cp "$out/$name.json" "$main/$out/${name}.refused${attempt}.json"
        mv "$out/$name.json" "$out/${name}.refused${attempt}.json"
      fi
      git -C "$main" add "$out" && git -C "$main" commit -q -m "Real-time run $out/$name (counted: $counted)" -- "$out"
      [ "$counted" = "True" ] && break
    done
  done
done
