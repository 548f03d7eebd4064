#!/bin/bash
# usage: bench/scripts/kill-active.sh OUT [maglev run args]: a 3 s realtime run whose
# controller `main` is SIGKILLed 1 s after the plant bound it; prints the verdict,
# the safe-state and held ticks, the touchdowns and what each peer did.
out=$1; shift
M=${MAGLEV:-./target/release/maglev}
rm -rf $out
$M run --duration 3 --out $out --json "$@" > /dev/null 2>&1 &
lp=$!
for i in $(seq 1 500); do grep -q 'as `main`' $out/plant.log 2>/dev/null && break; sleep 0.01; done
sleep 1
pid=$(grep 'as `main`' $out/plant.log | sed 's/.*bound the controller pid \([0-9]*\).*/\1/')
kill -9 $pid
wait $lp; echo "exit $?"
python3 - $out <<'PY'
import json,sys
r=json.load(open(sys.argv[1]+'/report.json'))
print('stable',r['stable'],'safe_state_ticks',r['safe_state_ticks'],'stale',r['stale_ticks'],'touchdowns',r['touchdown']['contacts'],'lost_at',r['controller']['lost_at_tick'], 'max r', r['max_radial_displacement_m'])
for p in r.get('peers',[]): print(' peer',p['name'],p['role'],'applied',p['applied_ticks'],'missed',p['missed'],'answered',p['answered'])
PY
