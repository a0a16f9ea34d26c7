#!/usr/bin/env bash
# One prepared hardware-GPU check, for one call of at most 8 minutes on a
# machine with a GPU and nothing else installed (no Rust, no Python).
#
#   tools/device_check.sh prepare      # here: release binary + GPU test binaries into target/device/ (stripped)
#   tools/device_check.sh run [OUT]    # there, from the repository root: writes OUT/device-check.json and OUT/summary.txt
#
# `run` needs only target/device/ (carry it) and the checkout's weights/ and
# tests/fixtures/. Every step has its own time limit (465 s in all), so one that hangs
# costs its limit and the rest still run; a step that fails is recorded with
# its exit status, not fatal. The JSON holds each step's output as it was
# printed (the bench and profile steps print JSON themselves).
set -uo pipefail
cd "$(dirname "$0")/.."
dev=target/device
# The GPU-against-CPU test binaries (with the binary, under the 64 MiB a
# device call carries).
tests=(kernels models lowering detector)

prepare() {
    set -e
    cargo build --release --bin vitped
    rm -rf "$dev"
    mkdir -p "$dev"
    cp target/release/vitped "$dev/vitped"
    cargo test --release --no-run --message-format=json "${tests[@]/#/--test=}" 2>/dev/null \
        | grep -o '"executable":"[^"]*"' | cut -d'"' -f4 | while read -r exe; do
        name=$(basename "$exe" | sed 's/-[0-9a-f]*$//')
        case " ${tests[*]} " in *" $name "*) cp "$exe" "$dev/test-$name" ;; esac
    done
    strip "$dev"/* 2>/dev/null || true
    du -sh "$dev"
    ls "$dev"
}

# step NAME SECONDS COMMAND...: runs it, keeps stdout in OUT/NAME.out and
# stderr in OUT/NAME.err, and its status and seconds in OUT/steps.tsv.
step() {
    local name=$1 secs=$2
    shift 2
    local t0=$SECONDS
    timeout "$secs" "$@" >"$out/$name.out" 2>"$out/$name.err"
    local rc=$?
    printf '%s\t%s\t%s\n' "$name" "$rc" "$((SECONDS - t0))" >>"$out/steps.tsv"
    echo "device-check: $name: exit $rc in $((SECONDS - t0)) s" >&2
}

json_string() {
    # A file as a JSON string (backslashes, quotes, tabs, newlines escaped).
    sed -e 's/\\/\\\\/g' -e 's/"/\\"/g' -e 's/\t/\\t/g' -e 's/\r//g' "$1" | awk 'BEGIN{ORS=""; print "\""} {if (NR>1) print "\\n"; print} END{print "\""}'
}

run() {
    out=${1:-${OUT:-target/device-check}}
    mkdir -p "$out"
    : >"$out/steps.tsv"
    local v="$dev/vitped"
    [ -x "$v" ] || { echo "no $v: run tools/device_check.sh prepare first, and carry $dev" >&2; exit 1; }
    step info 10 "$v" info
    for t in "${tests[@]}"; do
        [ -x "$dev/test-$t" ] && step "test-$t" 30 "$dev/test-$t" --test-threads 2
    done
    step bench 150 "$v" bench --backend both --batch 1 --batch 8 --batch 32 --runs 3 --json
    step bench-st224-4 20 "$v" bench --preset spatiotemporal-224 --backend both --batch 4 --runs 5 --json
    step profile-small-multimodal 15 "$v" profile --preset small-multimodal --backend gpu --batch 32 --json
    step profile-detector 15 "$v" profile --detector weights/nanodet-g-416.safetensors --backend gpu --batch 1 --json
    for k in tiled blocked subgroup; do
        step "bench-kernels-$k" 15 "$v" bench --backend gpu --kernels "$k" --batch 1 --batch 32 --runs 5 --json
    done
    for f in true false; do
        step "bench-fused-$f" 15 "$v" bench --backend gpu --fused-blocks "$f" --batch 1 --batch 32 --runs 5 --json
        step "bench-f16-weights-$f" 15 "$v" bench --backend gpu --f16-weights "$f" --batch 1 --batch 32 --runs 5 --json
        step "bench-f16-arithmetic-$f" 15 "$v" bench --backend both --f16-arithmetic "$f" --batch 1 --batch 32 --runs 5 --json
    done
    {
        printf '{"steps": {'
        local first=1
        while IFS=$'\t' read -r name rc secs; do
            [ $first = 1 ] || printf ','
            first=0
            printf '\n"%s": {"exit": %s, "seconds": %s, "stdout": %s, "stderr": %s}' \
                "$name" "$rc" "$secs" "$(json_string "$out/$name.out")" "$(json_string "$out/$name.err")"
        done <"$out/steps.tsv"
        printf '\n}}\n'
    } >"$out/device-check.json"
    {
        echo "# vitped device check, $(date -u +%FT%TZ)"
        grep -m1 -i "would use\|auto runs" "$out/info.out" || head -3 "$out/info.out"
        echo "## steps (name, exit, seconds)"
        cat "$out/steps.tsv"
        echo "## test results"
        grep -h "^test result" "$out"/test-*.out 2>/dev/null
    } >"$out/summary.txt"
    cat "$out/summary.txt"
}

case "${1:-}" in
    prepare) prepare ;;
    run) shift; run "$@" ;;
    *) echo "usage: tools/device_check.sh prepare | run [OUT]" >&2; exit 2 ;;
esac
