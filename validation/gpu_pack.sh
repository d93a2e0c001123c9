#!/usr/bin/env bash
# Here, before a lent-GPU session of the verdict campaign (docs/reproduction.md, "How a call
# advances it"): put what the device calls carry into the git-ignored .gpu/ folder.
#
#   bash validation/gpu_pack.sh [BASE_COMMIT]
#
# * .gpu/p1, .gpu/p2: the warp-lang wheel in two parts (../shared/gpu/pack_warp.sh), as ever;
# * .gpu/camp/c.tgz: the campaign's run directories (campaign/*.h5.run, a piece in progress),
#   gzipped, when there are any, to ride with .gpu/p1 in the first call;
# * .gpu/base: the warpgran package of BASE_COMMIT (default a9f3713, the engine of the campaign's
#   part 1), for the side-by-side bench of validation/gpu_call.sh --check.
set -eu
base=${1:-a9f3713}
cd "$(dirname "$0")/.."
bash ../shared/gpu/pack_warp.sh
mkdir -p .gpu/camp
rm -f .gpu/camp/c.tgz
runs=$(ls -d campaign/*.h5.run 2>/dev/null || true)
if [ -n "$runs" ]; then
    # only what is in progress: finished results stay here
    tar -czf .gpu/camp/c.tgz $runs
    echo "gpu_pack: campaign run directories packed: $runs ($(du -h .gpu/camp/c.tgz | cut -f1))"
else
    echo "gpu_pack: no campaign run directory in progress"
fi
rm -rf .gpu/base && mkdir -p .gpu/base
git archive "$base" warpgran | tar -x -C .gpu/base
echo "gpu_pack: .gpu/base holds warpgran at $base"
du -sh .gpu/p1 .gpu/p2 .gpu/camp .gpu/base
