//! A uniform grid over points for radius and k-nearest-neighbour queries.
//!
//! Written here rather than taken from a crate because the needs are small (cleaning, sample
//! elimination, PoU ball membership) and the build must stay deterministic: cells list point
//! indices in increasing order, so every query returns the same order on every run.

use glam::DVec3;

/// Points bucketed into cubic cells (compressed row storage: `start[c]..start[c+1]`).
pub(crate) struct Grid {
    origin: DVec3,
    inv_cell: f64,
    cell: f64,
    dims: [usize; 3],
    start: Vec<u32>,
    items: Vec<u32>,
}

impl Grid {
    /// A grid over `pts` with cells of side about `cell` (grown so there are at most
    /// `max_cells` cells).
    pub(crate) fn new(pts: &[DVec3], cell: f64, max_cells: usize) -> Grid {
        let mut lo = DVec3::splat(f64::INFINITY);
        let mut hi = DVec3::splat(f64::NEG_INFINITY);
        for p in pts {
            lo = lo.min(*p);
            hi = hi.max(*p);
        }
        if pts.is_empty() {
            lo = DVec3::ZERO;
            hi = DVec3::ZERO;
        }
        let ext = (hi - lo).max(DVec3::splat(1e-300));
        let mut cell = if cell > 0.0 && cell.is_finite() { cell } else { ext.max_element().max(1e-300) };
        let count = |c: f64| {
            let d = (ext / c).floor() + DVec3::ONE;
            d.x * d.y * d.z
        };
        while count(cell) > max_cells.max(1) as f64 {
            cell *= 1.26;
        }
        let d = (ext / cell).floor() + DVec3::ONE;
        let dims = [d.x as usize, d.y as usize, d.z as usize];
        let mut g = Grid { origin: lo, inv_cell: 1.0 / cell, cell, dims, start: vec![], items: vec![] };
        let ncell = dims[0] * dims[1] * dims[2];
        let mut counts = vec![0u32; ncell + 1];
        let keys: Vec<usize> = pts.iter().map(|p| g.key(g.coord(*p))).collect();
        for &k in &keys {
            counts[k + 1] += 1;
        }
        for c in 0..ncell {
            counts[c + 1] += counts[c];
        }
        let mut fill = counts.clone();
        let mut items = vec![0u32; pts.len()];
        for (i, &k) in keys.iter().enumerate() {
            items[fill[k] as usize] = i as u32;
            fill[k] += 1;
        }
        g.start = counts;
        g.items = items;
        g
    }

    fn coord(&self, p: DVec3) -> [usize; 3] {
        let q = (p - self.origin) * self.inv_cell;
        let c = |v: f64, n: usize| (v.max(0.0) as usize).min(n - 1);
        [c(q.x, self.dims[0]), c(q.y, self.dims[1]), c(q.z, self.dims[2])]
    }

    fn key(&self, c: [usize; 3]) -> usize {
        (c[2] * self.dims[1] + c[1]) * self.dims[0] + c[0]
    }

    fn cell_items(&self, c: [usize; 3]) -> &[u32] {
        let k = self.key(c);
        &self.items[self.start[k] as usize..self.start[k + 1] as usize]
    }

    /// Calls `f(i)` for every point index in the cells that the ball `(p, r)` touches (a
    /// superset of the points within `r`; the caller filters by distance).
    pub(crate) fn for_each_near(&self, p: DVec3, r: f64, mut f: impl FnMut(usize)) {
        let lo = self.coord(p - DVec3::splat(r));
        let hi = self.coord(p + DVec3::splat(r));
        for z in lo[2]..=hi[2] {
            for y in lo[1]..=hi[1] {
                for x in lo[0]..=hi[0] {
                    for &i in self.cell_items([x, y, z]) {
                        f(i as usize);
                    }
                }
            }
        }
    }

    /// Indices of the points within distance `r` of `p`, in increasing index order.
    pub(crate) fn within(&self, pts: &[DVec3], p: DVec3, r: f64, out: &mut Vec<usize>) {
        out.clear();
        let r2 = r * r;
        self.for_each_near(p, r, |i| {
            if pts[i].distance_squared(p) <= r2 {
                out.push(i);
            }
        });
        out.sort_unstable();
    }

    /// The `k` nearest points to `pts[q]` other than `q` itself, nearest first (ties by index).
    /// Searches rings of cells outward until the k-th distance is certain.
    pub(crate) fn knn(&self, pts: &[DVec3], q: usize, k: usize, out: &mut Vec<(f64, usize)>) {
        out.clear();
        let p = pts[q];
        let c = self.coord(p);
        let max_ring = self.dims.iter().copied().max().unwrap_or(1);
        for ring in 0..=max_ring {
            let lo = [c[0].saturating_sub(ring), c[1].saturating_sub(ring), c[2].saturating_sub(ring)];
            let hi = [
                (c[0] + ring).min(self.dims[0] - 1),
                (c[1] + ring).min(self.dims[1] - 1),
                (c[2] + ring).min(self.dims[2] - 1),
            ];
            for z in lo[2]..=hi[2] {
                for y in lo[1]..=hi[1] {
                    for x in lo[0]..=hi[0] {
                        let on_shell = x.abs_diff(c[0]) == ring || y.abs_diff(c[1]) == ring || z.abs_diff(c[2]) == ring;
                        if !on_shell {
                            continue;
                        }
                        for &i in self.cell_items([x, y, z]) {
                            let i = i as usize;
                            if i != q {
                                out.push((pts[i].distance_squared(p), i));
                            }
                        }
                    }
                }
            }
            if out.len() >= k {
                out.sort_unstable_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
                // Everything outside the searched cube is farther than `ring · cell`.
                let sure = ring as f64 * self.cell;
                if out[k - 1].0 <= sure * sure {
                    break;
                }
            }
        }
        out.sort_unstable_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        out.truncate(k);
    }
}
