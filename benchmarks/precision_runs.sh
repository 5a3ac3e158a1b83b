#!/usr/bin/env bash
# The coarse validation figures in f64 and in f32 on the CPU (docs/validation.md, "f32 beside
# f64"): the 2D dam break (dx 14.6 mm to 0.45 s, and dx 7.3 mm to 0.27 s), free sloshing
# (dx 4.88 mm, 4 s) and the solitary wave's run-up at H/d = 0.225 (dx 11.4 mm, 4.5 s).  The two
# precisions run side by side, one kernel thread each (about 10 minutes on 2 free cores).
# Usage: precision_runs.sh SRC_TREE OUT_DIR; the tables are OUT_DIR/<case>_<precision>.txt
set -u
SRC=$(realpath "$1"); mkdir -p "$2"; OUT=$(realpath "$2")
export PYTHONPATH=$SRC TAICHI_FPM_THREADS=1
cd "$SRC"
F="python3 -m taichi_fpm.cli"
one() {  # one precision: every case in turn
    local p=$1
    export TAICHI_FPM_CACHE=${TAICHI_FPM_CACHE:-/tmp/ticache_prec}_$p
    local com="--no-video -q --overwrite --precision $p"
    for c in "dam14 0.0146 0.45" "dam7 0.0073 0.27"; do
        set -- $c
        $F run scenes/dam_break_2d.yaml --set discretisation.dx=$2 --end-time $3 $com \
            --out "$OUT/$1_$p" > "$OUT/$1_$p.log" 2>&1
        $F validate dam_break_2d --existing --out "$OUT/$1_$p" --set discretisation.dx=$2 \
            > "$OUT/$1_$p.txt" 2>&1
    done
    $F run scenes/sloshing_free.yaml --set discretisation.dx=0.00488 --end-time 4 $com \
        --out "$OUT/slosh_$p" > "$OUT/slosh_$p.log" 2>&1
    $F validate sloshing_free --existing --out "$OUT/slosh_$p" \
        --set discretisation.dx=0.00488 > "$OUT/slosh_$p.txt" 2>&1
    local e="motions[0].height_ratio=0.225"
    $F run scenes/solitary_wave.yaml --set "$e" --set discretisation.dx=0.0114 --end-time 4.5 \
        $com --out "$OUT/solitary_$p" > "$OUT/solitary_$p.log" 2>&1
    $F validate solitary_wave --existing --out "$OUT/solitary_$p" --set "$e" \
        --set discretisation.dx=0.0114 > "$OUT/solitary_$p.txt" 2>&1
}
one f64 & one f32 & wait
echo all done > "$OUT/done"
