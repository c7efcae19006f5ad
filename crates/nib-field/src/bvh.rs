//! A bounding-volume hierarchy over the supports of a node's children.
//!
//! A blend of 10,000 primitives must cost about what the few primitives near the point cost
//! ([F05] Table 1's stalagmite): compactly supported children whose box does not contain the
//! point contribute exactly 0 and are skipped. Built once, by median split on the longest axis
//! of the box centres; queried by point or, for a batch chunk, by the chunk's box.

use crate::field::Aabb;
use glam::DVec3;

/// Leaves hold at most this many children.
const LEAF: usize = 4;

#[derive(Clone, Debug)]
struct BvhNode {
    bounds: Aabb,
    /// For a leaf: `[start, start + count)` in `order`; for an inner node: first child at
    /// `start` is `self + 1`, second child at `second`.
    start: u32,
    count: u32,
    second: u32,
}

/// A flattened BVH over a list of boxes.
#[derive(Clone, Debug)]
pub struct Bvh {
    nodes: Vec<BvhNode>,
    order: Vec<u32>,
    boxes: Vec<Aabb>,
}

impl Bvh {
    /// Build over `boxes` (empty boxes are never returned by queries).
    pub fn build(boxes: &[Aabb]) -> Bvh {
        let mut order: Vec<u32> = (0..boxes.len() as u32).filter(|&i| !boxes[i as usize].is_empty()).collect();
        let mut nodes = Vec::with_capacity(2 * order.len() / LEAF + 1);
        let n = order.len();
        if n > 0 {
            build_rec(boxes, &mut order, 0, n, &mut nodes);
        }
        // Leaf boxes in leaf order: a query reads them contiguously, not scattered by index.
        let boxes = order.iter().map(|&i| boxes[i as usize]).collect();
        Bvh { nodes, order, boxes }
    }

    /// Calls `visit(i)` for every box that contains `p`, in a fixed order.
    #[inline]
    pub fn query_point(&self, p: DVec3, mut visit: impl FnMut(usize)) {
        self.query(|b| b.contains(p), &mut visit);
    }

    /// Calls `visit(i)` for every box that overlaps `q`, in a fixed order.
    #[inline]
    pub fn query_box(&self, q: &Aabb, mut visit: impl FnMut(usize)) {
        self.query(|b| b.overlaps(q), &mut visit);
    }

    fn query(&self, hit: impl Fn(&Aabb) -> bool, visit: &mut impl FnMut(usize)) {
        if self.nodes.is_empty() {
            return;
        }
        let mut stack = [0u32; 64];
        let mut sp = 1;
        while sp > 0 {
            sp -= 1;
            let ni = stack[sp] as usize;
            let node = &self.nodes[ni];
            if !hit(&node.bounds) {
                continue;
            }
            if node.count > 0 {
                let leaf = node.start as usize..(node.start + node.count) as usize;
                for (&i, b) in self.order[leaf.clone()].iter().zip(&self.boxes[leaf]) {
                    if hit(b) {
                        visit(i as usize);
                    }
                }
            } else if sp + 2 <= stack.len() {
                stack[sp] = node.second;
                stack[sp + 1] = ni as u32 + 1;
                sp += 2;
            }
        }
    }
}

fn build_rec(boxes: &[Aabb], order: &mut [u32], start: usize, end: usize, nodes: &mut Vec<BvhNode>) -> usize {
    let slice = &mut order[start..end];
    let bounds = slice.iter().fold(Aabb::EMPTY, |b, &i| b.union(&boxes[i as usize]));
    let me = nodes.len();
    nodes.push(BvhNode { bounds, start: start as u32, count: 0, second: 0 });
    let n = end - start;
    // Depth is at most log2(n / LEAF) + 1 with median splits, far below the 64-entry stack.
    if n <= LEAF {
        nodes[me].count = n as u32;
        return me;
    }
    let cb = Aabb::of_points(slice.iter().map(|&i| boxes[i as usize].center()));
    let ext = cb.size();
    let axis = if ext.x >= ext.y && ext.x >= ext.z {
        0
    } else if ext.y >= ext.z {
        1
    } else {
        2
    };
    let mid = n / 2;
    slice.select_nth_unstable_by(mid, |&a, &b| {
        let ca = boxes[a as usize].center()[axis];
        let cb = boxes[b as usize].center()[axis];
        ca.total_cmp(&cb).then(a.cmp(&b))
    });
    build_rec(boxes, order, start, start + mid, nodes);
    let second = build_rec(boxes, order, start + mid, end, nodes);
    nodes[me].second = second as u32;
    me
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn query_finds_exactly_the_containing_boxes() {
        let mut rng = 12345u64;
        let mut next = || {
            rng ^= rng << 13;
            rng ^= rng >> 7;
            rng ^= rng << 17;
            (rng >> 11) as f64 / (1u64 << 53) as f64
        };
        let boxes: Vec<Aabb> = (0..500)
            .map(|_| {
                let c = DVec3::new(next(), next(), next()) * 10.0;
                Aabb::around(c, DVec3::splat(0.2 + next()))
            })
            .collect();
        let bvh = Bvh::build(&boxes);
        for _ in 0..200 {
            let p = DVec3::new(next(), next(), next()) * 10.0;
            let mut got = vec![];
            bvh.query_point(p, |i| got.push(i));
            got.sort();
            let want: Vec<usize> = (0..boxes.len()).filter(|&i| boxes[i].contains(p)).collect();
            assert_eq!(got, want);
        }
    }
}
