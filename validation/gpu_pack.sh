#!/usr/bin/env bash
# Here, before a lent-GPU session of the verdict campaign (docs/reproduction.md, "How a call
# advances it"): put what the device calls carry into the git-ignored .gpu/ folder.
#
#   bash validation/gpu_pack.sh [BASE_COMMIT]
#
# Every call carries the repository as well (19 MB on 2026-12-23, 32 MB on 2026-12-24, most of it the verdict's
# archives in docs/data), and a call carries at most 64 MiB, so the pieces are cut to fit:
# * .gpu/w1, .gpu/w2, .gpu/w3: the warp-lang wheel (../shared/gpu/pack_warp.sh's two 41 MB
#   parts) re-cut into three parts of about 28 MB (w.aa, w.ab, w.ac), one a call;
# * .gpu/camp/c.tgz.aa, .gpu/camp2/c.tgz.ab: the campaign's run directories (campaign/*.h5.run,
#   a piece in progress), gzipped and split in two halves, when there are any: the first rides
#   with w1 in the first call, the second with w2 in the second (a 16 MB piece beside one
#   warp-lang part and the repository: 28 + 8 + 19 MB);
# * .gpu/base: the warpgran package of BASE_COMMIT (default a9f3713, the engine of the campaign's
#   part 1), for the side-by-side bench of validation/gpu_call.sh --check, with w3 in the third.
#
# The calls (validation/gpu_call.sh's header): 1 and 2 copy their parts into /tmp/wp, 3 runs.
set -eu
base=${1:-a9f3713}
cd "$(dirname "$0")/.."
bash ../shared/gpu/pack_warp.sh
rm -rf .gpu/w1 .gpu/w2 .gpu/w3 && mkdir -p .gpu/w1 .gpu/w2 .gpu/w3
cat .gpu/p1/part00 .gpu/p2/part01 > .gpu/w.all && (cd .gpu && split -n 3 w.all w. && rm w.all)
mv .gpu/w.aa .gpu/w1/ && mv .gpu/w.ab .gpu/w2/ && mv .gpu/w.ac .gpu/w3/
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
du -sh .gpu/w1 .gpu/w2 .gpu/w3 .gpu/camp .gpu/camp2 .gpu/base
repo=$(git ls-files -z | xargs -0 du -cb | tail -1 | cut -f1)
echo "gpu_pack: the repository the calls carry: $repo bytes tracked"
# each call carries the repository and two of the folders; past 64 MiB the device refuses the
# call before it starts (2026-12-24: two 10 MB records in docs/data did that), so say so here
limit=$((64 * 1024 * 1024))
for pair in "w1 camp" "w2 camp2" "w3 base"; do
    set -- $pair
    total=$((repo + $(du -sb ".gpu/$1" | cut -f1) + $(du -sb ".gpu/$2" | cut -f1)))
    if [ "$total" -gt "$limit" ]; then
        echo "gpu_pack: error: the call carrying .gpu/$1 and .gpu/$2 would be $total bytes, past the 64 MiB ($limit) a call carries; shrink what is tracked (git ls-files | xargs du -b | sort -n | tail)" >&2
        exit 1
    fi
done
