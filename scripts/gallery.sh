#!/usr/bin/env bash
# Regenerate docs/gallery: every example rendered to PNG (and SVG), plus the `nib eval`
# figures of the small examples in docs/gallery/eval.txt. The [F05] Table 1 large models in
# examples/paper are rendered only: their 2x reference takes minutes (see `nib bench`).
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release -p nib-cli
out=docs/gallery
mkdir -p "$out"
: > "$out/eval.txt"
for f in examples/*.rhai; do
  name=$(basename "$f" .rhai)
  ./target/release/nib render "$f" -o "$out/$name.png" -o "$out/$name.svg" -o "/tmp/nib-gallery-$name.json"
  echo "== $name" >> "$out/eval.txt"
  ./target/release/nib eval "$f" "/tmp/nib-gallery-$name.json" >> "$out/eval.txt"
done
# Meshes ([FT] Ch. 3) and HRBF surfaces ([VB10]); they read ../shared/data/models. Meshes are
# scored against their own ray-cast reference; point drawings have no stroke metric.
for f in examples/mesh/*.rhai; do
  name=mesh-$(basename "$f" .rhai)
  ./target/release/nib render "$f" -o "$out/$name.png" -o "$out/$name.svg" -o "/tmp/nib-gallery-$name.json"
  echo "== $name" >> "$out/eval.txt"
  ./target/release/nib eval "$f" "/tmp/nib-gallery-$name.json" >> "$out/eval.txt"
done
for f in examples/hrbf/*.rhai examples/points/*.rhai; do
  name=$(basename "$(dirname "$f")")-$(basename "$f" .rhai)
  ./target/release/nib render "$f" -o "$out/$name.png"
done
for f in examples/paper/*.rhai; do
  name=$(basename "$f" .rhai)
  ./target/release/nib render "$f" -o "$out/$name.png"
done
cat "$out/eval.txt"
