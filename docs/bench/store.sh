#!/usr/bin/env bash
# BENCHMARKS.md, "The KB in a SPARQL store": KB load from an Oxigraph server against
# from the files (the same KB), and episode writes per second. Needs `oxigraph`
# (pip install oxigraph==0.5.13) and a built asmkb (ASMKB, default target/release/asmkb).
set -euo pipefail
cd "$(dirname "$0")/../.."
ASMKB=${ASMKB:-target/release/asmkb}
N=${N:-20}
dir=$(mktemp -d)
port=$(python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1",0)); print(s.getsockname()[1])')
oxigraph serve --location "$dir/db" --bind "127.0.0.1:$port" >/dev/null 2>&1 &
pid=$!
trap 'kill $pid 2>/dev/null; wait $pid 2>/dev/null; rm -rf "$dir"' EXIT
url="http://127.0.0.1:$port/query"
until curl -sf "$url?query=ASK%7B%7D" >/dev/null 2>&1; do sleep 0.1; done
$ASMKB kb push --kb-endpoint "$url" | tail -1
median() { sort -n | awk '{a[NR]=$1} END {print a[int((NR+1)/2)]}'; }
timeit() { # N runs of "$@", the median wall time in ms
  for _ in $(seq "$N"); do
    s=$(date +%s%N); "$@" >/dev/null; e=$(date +%s%N); echo $(( (e - s) / 1000000 ))
  done | median
}
echo "check (KB only), files:    $(timeit $ASMKB check) ms"
echo "check (KB only), endpoint: $(timeit $ASMKB check --kb-endpoint "$url") ms"
echo "check paper-example, files:    $(timeit $ASMKB check examples/paper-example.yaml) ms"
echo "check paper-example, endpoint: $(timeit $ASMKB check examples/paper-example.yaml --kb-endpoint "$url") ms"
T=${T:-1000}
for target in none "$url" "$dir/episodes.ttl"; do
  s=$(date +%s%N)
  if [ "$target" = none ]; then
    $ASMKB eval examples/paper-example.yaml --trials "$T" --arms repairs --threads 1 -q >/dev/null 2>&1
  else
    $ASMKB eval examples/paper-example.yaml --trials "$T" --arms repairs --threads 1 -q --record-to "$target" --cell bench >/dev/null 2>&1
  fi
  e=$(date +%s%N)
  echo "eval $T trials, --threads 1, record to $target: $(( (e - s) / 1000000 )) ms"
done
