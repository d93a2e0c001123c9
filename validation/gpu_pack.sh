#!/usr/bin/env bash
# Here, before a lent-GPU session of the verdict campaign (docs/reproduction.md, "How a call
# advances it"): put what the device calls carry into the git-ignored .gpu/ folder.
#
#   bash validation/gpu_pack.sh [BASE_COMMIT]
#
# * .gpu/p1, .gpu/p2: the warp-lang wheel in two parts (../shared/gpu/pack_warp.sh), as ever;
# * .gpu/camp/c.tgz.aa, .gpu/camp2/c.tgz.ab: the campaign's run directories (campaign/*.h5.run,
#   a piece in progress), gzipped and split in two halves, when there are any: the first rides
#   with .gpu/p1 in the first call, the second with .gpu/p2 in the second (a 19 MB piece beside
#   one 41 MB warp-lang part and the repository would pass the 64 MiB a call carries);
# * .gpu/base: the warpgran package of BASE_COMMIT (default a9f3713, the engine of the campaign's
#   part 1), for the side-by-side bench of validation/gpu_call.sh --check.
set -eu
base=${1:-a9f3713}
cd "$(dirname "$0")/.."
bash ../shared/gpu/pack_warp.sh
rm -rf .gpu/camp .gpu/camp2 && mkdir -p .gpu/camp .gpu/camp2
runs=$(ls -d campaign/*.h5.run 2>/dev/null || true)
if [ -n "$runs" ]; then
    # only what is in progress: finished results stay here
    tar -czf .gpu/camp/c.tgz $runs
    echo "gpu_pack: campaign run directories packed: $runs ($(du -h .gpu/camp/c.tgz | cut -f1))"
    (cd .gpu/camp && split -n 2 c.tgz c.tgz. && rm c.tgz && mv c.tgz.ab ../camp2/)
else
    echo "gpu_pack: no campaign run directory in progress"
fi
rm -rf .gpu/base && mkdir -p .gpu/base
git archive "$base" warpgran | tar -x -C .gpu/base
echo "gpu_pack: .gpu/base holds warpgran at $base"
du -sh .gpu/p1 .gpu/p2 .gpu/camp .gpu/camp2 .gpu/base
