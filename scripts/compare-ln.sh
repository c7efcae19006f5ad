#!/usr/bin/env bash
# Time nib against fogleman/ln (Go) on the same meshes and cameras, 1024², fov 30.
#
# ln is built in a scratch folder outside the repository from a local checkout given as $LN_SRC
# (nothing of it is committed here); its module needs github.com/fogleman/gg from the Go proxy.
# ln draws every triangle edge with hidden lines removed; nib draws contours, creases and
# boundaries (column 4) and, for a like-for-like line count, every edge as a per-edge stroke
# with its hidden parts removed (column 5). Times are the render alone (no loading, no writing),
# best of three.
set -euo pipefail
: "${LN_SRC:?set LN_SRC to a checkout of github.com/fogleman/ln}"
root=$(cd "$(dirname "$0")/.." && pwd)
data=${NIB_DATA:-$root/../shared/data/models}
scratch=$(mktemp -d)
cp -r "$LN_SRC" "$scratch/ln"
printf 'module github.com/fogleman/ln\n\ngo 1.21\n\nrequire github.com/fogleman/gg v1.3.0\n' > "$scratch/ln/go.mod"
mkdir -p "$scratch/cmd"
cat > "$scratch/cmd/main.go" <<'GO'
package main

import (
	"fmt"
	"os"
	"strconv"
	"time"

	"github.com/fogleman/ln/ln"
)

func f(s string) float64 { v, _ := strconv.ParseFloat(s, 64); return v }

func main() {
	a := os.Args[1:] // obj ex ey ez cx cy cz size out.svg step
	mesh, err := ln.LoadOBJ(a[0])
	if err != nil {
		panic(err)
	}
	scene := ln.Scene{}
	scene.Add(mesh)
	size := f(a[7])
	t := time.Now()
	paths := scene.Render(ln.Vector{f(a[1]), f(a[2]), f(a[3])}, ln.Vector{f(a[4]), f(a[5]), f(a[6])},
		ln.Vector{0, 1, 0}, size, size, 30, 0.01, 1e6, f(a[9]))
	fmt.Printf("%.2f\n", time.Since(t).Seconds()*1e3)
	paths.WriteToSVG(a[8], size, size)
}
GO
printf 'module lnbench\n\ngo 1.21\n\nrequire github.com/fogleman/ln v0.0.0\n\nreplace github.com/fogleman/ln => ./ln\n' > "$scratch/go.mod"
(cd "$scratch" && go mod tidy >/dev/null 2>&1 && go build -o lnbench ./cmd)
(cd "$root" && cargo build --release -p nib-cli >/dev/null 2>&1)
nib=$root/target/release/nib
best() { sort -g | head -1; }
echo "| mesh | triangles | ln (all edges, HLR) | nib (contours, creases) | nib (all edges as strokes, HLR) | ln / nib |"
echo "| --- | ---: | ---: | ---: | ---: | ---: |"
while read -r name ex ey ez cx cy cz step; do
  for mode in lines edges; do
    extra=""
    [ "$mode" = edges ] && extra=', #{ edges: #{ dihedral: 0.0001 } }'
    printf 'scene(#{ model: mesh("%s"%s), camera: camera(#{ eye: [%s, %s, %s], target: [%s, %s, %s], fov: 30, width: 1024, height: 1024 }) })\n' \
      "$data/$name.obj" "$extra" "$ex" "$ey" "$ez" "$cx" "$cy" "$cz" > "$scratch/$name-$mode.rhai"
  done
  t_ln=$(for i in 1 2 3; do "$scratch/lnbench" "$data/$name.obj" "$ex" "$ey" "$ez" "$cx" "$cy" "$cz" 1024 "$scratch/ln.svg" "$step"; done | best)
  t_nib() {
    for i in 1 2 3; do
      "$nib" render "$scratch/$name-$1.rhai" -o "$scratch/nib.svg" --stats "$scratch/st.json" 2>/dev/null
      python3 -c "import json;print(1e3*json.load(open('$scratch/st.json'))['frames'][0]['seconds']['total'])"
    done | best
  }
  a=$(t_nib lines); b=$(t_nib edges)
  tris=$(grep -c '^f ' "$data/$name.obj")
  echo "| $name | $tris | $t_ln ms | $a ms | $b ms | $(python3 -c "print(f'{$t_ln/$a:.0f}× / {$t_ln/$b:.0f}×')") |"
done <<'EOL'
bunny-lowres 12 12 34 0 4.8 0 0.05
spot-lowres 1.5 1.2 3.5 0 0.15 0.19 0.005
hand-lowres 0.8 0.9 2.0 0 0.47 0.05 0.003
EOL
rm -rf "$scratch"
