#!/usr/bin/env python3
"""The peer of `asmkb`'s Turtle load: pyoxigraph on the same 1,000,002-triple file.

Writes the file `benches/load.rs` generates (same text, byte for byte), then loads it
into an in-memory pyoxigraph Store with `load` and with `bulk_load` and runs a COUNT,
printing the wall time and peak RSS of each. The asmkb side of the comparison is

    /usr/bin/time -v target/release/asmkb query --no-kb --kb FILE \
        'SELECT (COUNT(*) AS ?n) WHERE { ?s ?p ?o }'

Usage: python3 benches/peers/turtle_load.py OUT.ttl [load|bulk_load|write]
(pip install pyoxigraph==0.5.13). Each mode runs in its own process so that peak RSS
is the mode's own.
"""
import resource
import sys
import time


def generate(path, n=1_000_002):
    head = (
        "@prefix ex: <http://example.org/gen#> .\n"
        "@prefix xsd: <http://www.w3.org/2001/XMLSchema#> .\n"
        "@prefix rdfs: <http://www.w3.org/2000/01/rdf-schema#> .\n"
    )
    out = [head]
    i = written = 0
    while written < n:
        out.append(
            f"ex:part{i} a ex:Type{i % 97} ; rdfs:label \"part {i}\" ; ex:feature ex:f{i} .\n"
            f"ex:f{i} a ex:Bore ; ex:diameter {2 + i % 20}.{i % 10} ; ex:length {5 + i % 50}.0 .\n"
        )
        written += 6
        i += 1
    with open(path, "w") as f:
        f.write("".join(out))


def main():
    path = sys.argv[1]
    mode = sys.argv[2] if len(sys.argv) > 2 else "write"
    if mode == "write":
        generate(path)
        return
    import pyoxigraph as ox

    t0 = time.perf_counter()
    store = ox.Store()
    if mode == "bulk_load":
        store.bulk_load(path=path, format=ox.RdfFormat.TURTLE)
    else:
        store.load(path=path, format=ox.RdfFormat.TURTLE)
    n = next(iter(store.query("SELECT (COUNT(*) AS ?n) WHERE { ?s ?p ?o }")))[0].value
    dt = time.perf_counter() - t0
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"pyoxigraph {mode}: {n} triples in {dt:.2f} s, peak RSS {rss:.0f} MB")


if __name__ == "__main__":
    main()
