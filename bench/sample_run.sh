#!/bin/sh
# Every $4 seconds until process $1 ends: epoch, CPU seconds of $1 and its children so far,
# its resident memory (kB), the bytes under folder $2, and the last progress label of log $3.
# bench/scale.py reads these lines to split CPU time by stage and find the peak disk and memory.
pid=$1; dir=$2; log=$3; every=${4:-5}
tck=$(getconf CLK_TCK)
while kill -0 "$pid" 2>/dev/null; do
  cpu=0
  for p in $pid $(pgrep -P "$pid"); do
    t=$(awk '{print $14+$15+$16+$17}' /proc/$p/stat 2>/dev/null || echo 0); cpu=$((cpu + t))
  done
  rss=$(awk '/VmRSS/ {print $2}' /proc/$pid/status 2>/dev/null)
  for p in $(pgrep -P "$pid"); do r=$(awk '/VmRSS/ {print $2}' /proc/$p/status 2>/dev/null); [ -n "$r" ] && [ "$r" -gt "${rss:-0}" ] && rss=$r; done
  du=$(du -sb "$dir" 2>/dev/null | cut -f1)
  label=$(tail -c 400 "$log" 2>/dev/null | tr '\r' '\n' | grep -v '^$' | tail -1 | sed 's/  .*//')
  echo "$(date +%s.%N | cut -c1-14) $(echo "$cpu $tck" | awk '{printf "%.2f", $1/$2}') ${rss:-0} ${du:-0} $label"
  sleep "$every"
done
