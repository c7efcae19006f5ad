#!/usr/bin/env bash
# Regenerate docs/gallery: every example rendered to PNG (and SVG), plus the eval figures.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release -p nib-cli
out=docs/gallery
mkdir -p "$out"
: > "$out/eval.txt"
for f in examples/*.rhai examples/paper/*.rhai; do
  name=$(basename "$f" .rhai)
  ./target/release/nib render "$f" -o "$out/$name.png" -o "$out/$name.svg" -o "/tmp/nib-gallery-$name.json"
  echo "== $name" >> "$out/eval.txt"
  ./target/release/nib eval "$f" "/tmp/nib-gallery-$name.json" >> "$out/eval.txt"
done
cat "$out/eval.txt"
