#!/usr/bin/env bash
# Render the scenes that reproduce the kind of [F05]'s figures into docs/gallery/figures.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release -p nib-cli
nib=./target/release/nib
out=docs/gallery/figures
mkdir -p "$out"
for d in contour first second cross stipple; do
  w=0.6; [ "$d" = stipple ] && w=1.4
  $nib render examples/figures/fig6-directions.rhai -o "$out/fig6-$d.png" \
    --set "interior=#{ measure: \"light\", lower: 0.25, upper: 0.85, direction: \"$d\", length: 12, width: $w }"
done
$nib render examples/figures/fig5-thresholds.rhai -o "$out/fig5-many.png"
$nib render examples/figures/fig5-thresholds.rhai -o "$out/fig5-few.png" \
  --set 'interior=#{ lower: 0.5, upper: 0.95, direction: "contour", length: 12 }'
$nib render examples/figures/fig9-light.rhai -o "$out/fig9-above.png"
$nib render examples/figures/fig9-light.rhai -o "$out/fig9-below.png" --set 'lights=[light([0.5, -5, 2])]'
# Fig. 10, the goblet dissection: features only, silhouettes + features, and with hatching.
$nib render examples/goblet.rhai -o "$out/fig10-outline.png"
$nib render examples/goblet.rhai -o "$out/fig10-all.png" --set particles=6000 \
  --set 'interior=#{ measure: "light", lower: 0.3, upper: 0.9, direction: "first", length: 10, width: 0.5 }'
# Fig. 8, surfel sizes: small discs leave holes where hidden lines leak through (drawn dashed),
# the default covers the surface, large discs stick out past the outline.
for k in 0.3 0.75 1.5; do
  $nib render examples/csg.rhai -o "$out/fig8-surfels-$k.png" --hidden \
    --set 'hidden="surfel"' --set "surfel_scale=$k"
done
ls "$out"
