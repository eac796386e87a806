#!/bin/sh
# Fills fuzz/corpus/<target>/ with the repository's real inputs (the corpus folders are
# not committed). Run from anywhere; ASMKB overrides how the binary is run.
set -eu
here=$(cd "$(dirname "$0")" && pwd)
repo=$(dirname "$here")
cd "$repo"
asmkb=${ASMKB:-"cargo run --release --quiet --"}
c="$here/corpus"
mkdir -p "$c/mission" "$c/rules" "$c/bt_xml" "$c/check_turtle" "$c/sparql"
for f in examples/*.yaml tests/fixtures/*/*.yaml; do
    cp "$f" "$c/mission/$(echo "$f" | tr / _)"
done
for f in rules/*.dl tests/fixtures/rules/*.dl; do
    cp "$f" "$c/rules/$(echo "$f" | tr / _)"
done
for f in kb/*.ttl ontology/*.ttl tests/fixtures/*/*.ttl; do
    cp "$f" "$c/check_turtle/$(echo "$f" | tr / _)"
done
for f in tests/fixtures/bt/*.xml; do
    cp "$f" "$c/bt_xml/$(echo "$f" | tr / _)"
done
cp "$here"/seeds/bt_xml/* "$c/bt_xml/"
cp "$here"/seeds/sparql/* "$c/sparql/"
for m in examples/paper-example.yaml examples/wrs2020-belt-drive.yaml; do
    $asmkb bt "$m" -o "$c/bt_xml/$(basename "$m" .yaml).xml"
done
# The fuzz-found regression inputs are seeds too.
for t in mission rules bt_xml check_turtle sparql; do
    if [ -d "tests/fixtures/fuzz/$t" ]; then
        cp tests/fixtures/fuzz/"$t"/* "$c/$t/" 2>/dev/null || true
    fi
done
for t in mission rules bt_xml check_turtle sparql; do
    echo "$t: $(ls "$c/$t" | wc -l) seeds"
done
