#!/usr/bin/env bash
# Advance the verdict campaign (docs/reproduction.md, "Verdict campaign") by one call of at most
# SECONDS on the device at hand, then stop it with SIGTERM: every batch checkpoints at the end of
# its cycle and exits 143, and the next call continues from there (--resume). When every batch
# is done the ensemble writes campaign/long_range.h5 and removes the run directory.
#
#   bash validation/campaign.sh 540            # from the repository root; campaign/ is git-ignored
#   bash validation/campaign.sh 540 configs/campaign/long_range_phi075_1.toml   # a piece of part 2
#   bash validation/campaign.sh 540 CONFIG --set run.engine=onchip   # further ensemble options
#
# CONFIG (default configs/campaign/long_range.toml) writes campaign/<its name>.h5. The run
# directory campaign/<name>.h5.run/ is what travels between machines: copy it back after each
# call (the lent-GPU recipe in docs/reproduction.md carries it both ways).
set -u
budget=${1:?usage: validation/campaign.sh SECONDS [CONFIG]}
config=${2:-configs/campaign/long_range.toml}
shift $(( $# < 2 ? $# : 2 ))
cd "$(dirname "$0")/.."
[ -f "$config" ] || { echo "campaign.sh: CONFIG: no such file: $config" >&2; exit 2; }
name=$(basename "$config" .toml)
mkdir -p campaign
t0=$(date +%s)
timeout -s TERM -k 90 "$budget" python -m warpgran.ensemble "$config" \
    --out "campaign/$name.h5" --resume --checkpoint-every 120 --no-figure "$@" 2>&1 | tee -a campaign/log.txt
rc=${PIPESTATUS[0]}
echo "campaign call ($name): exit $rc after $(( $(date +%s) - t0 )) s ($(date -u +%FT%TZ))" | tee -a campaign/log.txt
case $rc in 0|143|124) exit 0 ;; *) exit "$rc" ;; esac
