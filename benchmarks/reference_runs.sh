#!/usr/bin/env bash
# Seven short coarse runs (2D and 3D dam breaks, an obstacle, moving and turning walls) whose
# outputs benchmarks/compare_runs.py compares bit for bit across a refactor (about 5 minutes
# on 2 cores).  Usage: reference_runs.sh SRC_TREE OUT_DIR
set -u
SRC=$(realpath "$1"); mkdir -p "$2"; OUT=$(realpath "$2")
export PYTHONPATH=$SRC TAICHI_FPM_CACHE=${TAICHI_FPM_CACHE:-/tmp/ticache_ref_$(basename $OUT)}
cd $SRC
R="python3 -m taichi_fpm.cli run"
COM="--no-video -q --overwrite --set output.fields=[npz] --set output.fps=20 --set output.checkpoint_interval=0"
$R scenes/dam_break_2d.yaml --set discretisation.dx=0.0073 --end-time 0.35 $COM --out $OUT/dam2d > $OUT/dam2d.txt 2>&1
$R scenes/dam_break_2d_obstacle.yaml --set discretisation.dx=0.0146 --end-time 0.3 $COM --out $OUT/dam2d_obst > $OUT/dam2d_obst.txt 2>&1
$R scenes/dam_break_3d_obstacle.yaml --set discretisation.dx=0.0292 --end-time 0.1 $COM --out $OUT/dam3d > $OUT/dam3d.txt 2>&1
$R scenes/solitary_wave.yaml --set discretisation.dx=0.015 --end-time 0.6 $COM --out $OUT/solitary > $OUT/solitary.txt 2>&1
$R scenes/sloshing_model_b.yaml --set discretisation.dx=0.00976 --end-time 0.4 $COM --out $OUT/slosh_b > $OUT/slosh_b.txt 2>&1
$R scenes/sloshing_model_b.yaml --set discretisation.dx=0.0146 --set "motions=[{moves: tank, type: roll, amplitude_deg: 4, period: 1.0, pivot: [0.2325, 0.15], ramp_periods: 1}]" --end-time 0.3 $COM --out $OUT/roll > $OUT/roll.txt 2>&1
$R scenes/hydrostatic_tank_3d.yaml --set time.dt_max=0.005 --end-time 0.1 $COM --out $OUT/hydro3d > $OUT/hydro3d.txt 2>&1
echo all done > $OUT/done
