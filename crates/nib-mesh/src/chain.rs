//! Chaining ([FT] §3.1 step 2): link segments (silhouette edges, contour pieces) into long
//! chains by following the segment graph.
//!
//! Nodes are opaque ids (mesh vertices for edges, mesh edges for interpolated contours); only
//! their image positions are used, to go straight on at junctions and to join ends across
//! small gaps. Walks start at chain ends (nodes with one segment), then at junctions, then
//! close the remaining cycles; at a junction the walk continues along the unused segment that
//! turns least, if it turns less than `max_turn_deg`. Afterwards chain ends closer than
//! `gap_px` are joined, nearest pairs first; a chain whose two ends meet becomes closed.
//!
//! Guarantees: every segment is used exactly once (property-tested), the result depends only
//! on the input order. Walks are capped by the segment count (they cannot run longer).

use glam::DVec2;

/// Chaining settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ChainConfig {
    /// Join chain ends closer than this in the image, pixels.
    pub gap_px: f64,
    /// At a junction, go on only along a segment turning less than this, degrees.
    pub max_turn_deg: f64,
}

impl Default for ChainConfig {
    fn default() -> Self {
        ChainConfig { gap_px: 1.5, max_turn_deg: 60.0 }
    }
}

/// A chain of nodes; consecutive nodes were joined by a segment or a bridged gap.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Chain {
    /// Node ids in order (a closed chain does not repeat its first node).
    pub nodes: Vec<u32>,
    /// Whether the last node connects back to the first.
    pub closed: bool,
}

/// Counts from chaining.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ChainStats {
    /// Chains made.
    pub chains: usize,
    /// Of which closed.
    pub closed: usize,
    /// Gaps bridged between distinct nodes.
    pub gaps_joined: usize,
}

/// Link segments (pairs of node ids) into chains; `px(node)` is the node's image position.
pub fn chain_segments(segs: &[[u32; 2]], px: &dyn Fn(u32) -> DVec2, cfg: &ChainConfig) -> (Vec<Chain>, ChainStats) {
    // Local node numbering by sorting ids (deterministic, no hashing).
    let mut ids: Vec<u32> = segs.iter().flatten().copied().collect();
    ids.sort_unstable();
    ids.dedup();
    let local = |id: u32| ids.binary_search(&id).unwrap_or(0) as u32;
    let nn = ids.len();
    let pos: Vec<DVec2> = ids.iter().map(|&i| px(i)).collect();
    // CSR incidence: node -> segments.
    let mut start = vec![0u32; nn + 1];
    let ls: Vec<[u32; 2]> = segs.iter().map(|s| [local(s[0]), local(s[1])]).collect();
    for s in &ls {
        start[s[0] as usize + 1] += 1;
        start[s[1] as usize + 1] += 1;
    }
    for i in 0..nn {
        start[i + 1] += start[i];
    }
    let mut fill = start.clone();
    let mut inc = vec![0u32; 2 * ls.len()];
    for (k, s) in ls.iter().enumerate() {
        for &v in s {
            inc[fill[v as usize] as usize] = k as u32;
            fill[v as usize] += 1;
        }
    }
    let deg = |v: usize| (start[v + 1] - start[v]) as usize;
    let mut used = vec![false; ls.len()];
    let cos_max = cfg.max_turn_deg.to_radians().cos();
    let mut raw: Vec<Chain> = vec![];

    let walk = |v0: u32, first: u32, used: &mut Vec<bool>| -> Chain {
        let mut nodes = vec![v0];
        let mut v = v0;
        let mut seg = first;
        // Capped: each step consumes an unused segment.
        for _ in 0..ls.len() {
            used[seg as usize] = true;
            let s = ls[seg as usize];
            let w = if s[0] == v { s[1] } else { s[0] };
            let dir_in = (pos[w as usize] - pos[v as usize]).normalize_or_zero();
            nodes.push(w);
            v = w;
            let cands = &inc[start[v as usize] as usize..start[v as usize + 1] as usize];
            let free: Vec<u32> = cands.iter().copied().filter(|&k| !used[k as usize]).collect();
            let next = match free.len() {
                0 => None,
                1 if deg(v as usize) == 2 => Some(free[0]),
                _ => {
                    // Junction (or a pass through one): straightest continuation.
                    let mut best: Option<(f64, u32)> = None;
                    for &k in &free {
                        let s = ls[k as usize];
                        let o = if s[0] == v { s[1] } else { s[0] };
                        let d = (pos[o as usize] - pos[v as usize]).normalize_or_zero();
                        let c = d.dot(dir_in);
                        if c >= cos_max && best.is_none_or(|(bc, _)| c > bc) {
                            best = Some((c, k));
                        }
                    }
                    best.map(|b| b.1)
                }
            };
            match next {
                Some(k) => seg = k,
                None => break,
            }
        }
        let closed = nodes.len() > 3 && nodes.first() == nodes.last();
        if closed {
            nodes.pop();
        }
        Chain { nodes, closed }
    };

    // Ends first, then junctions, then cycles.
    for pass in 0..3 {
        for v in 0..nn {
            let ok = match pass {
                0 => deg(v) == 1,
                1 => deg(v) > 2,
                _ => true,
            };
            if !ok {
                continue;
            }
            loop {
                let first = inc[start[v] as usize..start[v + 1] as usize].iter().copied().find(|&k| !used[k as usize]);
                match first {
                    Some(k) => raw.push(walk(v as u32, k, &mut used)),
                    None => break,
                }
            }
        }
    }
    let (mut chains, gaps) = join_ends(raw, &pos, cfg.gap_px);
    for c in &mut chains {
        for n in &mut c.nodes {
            *n = ids[*n as usize];
        }
    }
    let st = ChainStats { chains: chains.len(), closed: chains.iter().filter(|c| c.closed).count(), gaps_joined: gaps };
    (chains, st)
}

/// Join open chain ends within `gap` pixels (local node numbering), nearest pairs first.
fn join_ends(chains: Vec<Chain>, pos: &[DVec2], gap: f64) -> (Vec<Chain>, usize) {
    let n = chains.len();
    // End 2c = start of chain c, 2c+1 = its end.
    let end_node = |e: usize| {
        let c = &chains[e / 2];
        if e % 2 == 0 {
            c.nodes[0]
        } else {
            *c.nodes.last().unwrap()
        }
    };
    let open: Vec<usize> = (0..2 * n).filter(|&e| !chains[e / 2].closed).collect();
    // Candidate pairs via a grid of cell `gap` (at least one pixel).
    let cell = gap.max(1.0);
    let key = |p: DVec2| ((p.x / cell).floor() as i64, (p.y / cell).floor() as i64);
    let mut grid: Vec<((i64, i64), usize)> = open.iter().map(|&e| (key(pos[end_node(e) as usize]), e)).collect();
    grid.sort_unstable();
    let mut pairs: Vec<(f64, usize, usize)> = vec![];
    for &(k, e) in &grid {
        for dx in -1..=1 {
            for dy in -1..=1 {
                let kk = (k.0 + dx, k.1 + dy);
                let lo = grid.partition_point(|g| g.0 < kk);
                for &(k2, f) in &grid[lo..] {
                    if k2 != kk {
                        break;
                    }
                    if f <= e || (f / 2 == e / 2 && chains[e / 2].nodes.len() < 3) {
                        continue;
                    }
                    let (a, b) = (end_node(e), end_node(f));
                    let d = (pos[a as usize] - pos[b as usize]).length();
                    if d <= gap || a == b {
                        pairs.push((d, e, f));
                    }
                }
            }
        }
    }
    pairs.sort_by(|x, y| x.0.total_cmp(&y.0).then(x.1.cmp(&y.1)).then(x.2.cmp(&y.2)));
    let mut partner = vec![usize::MAX; 2 * n];
    let mut gaps = 0;
    for (_, e, f) in pairs {
        if partner[e] == usize::MAX && partner[f] == usize::MAX {
            partner[e] = f;
            partner[f] = e;
        }
    }
    // Walk the groups of linked chains.
    let mut done = vec![false; n];
    let mut out = vec![];
    let emit = |seq: Vec<(usize, bool)>, closed: bool, gaps: &mut usize| {
        let mut nodes: Vec<u32> = vec![];
        for (c, fwd) in seq {
            let mut ns = chains[c].nodes.clone();
            if !fwd {
                ns.reverse();
            }
            if let (Some(&last), Some(&first)) = (nodes.last(), ns.first()) {
                if last == first {
                    nodes.pop();
                } else {
                    *gaps += 1;
                }
            }
            nodes.extend(ns);
        }
        let mut closed = closed;
        if closed && nodes.len() > 1 {
            if nodes.first() == nodes.last() {
                nodes.pop();
            } else {
                *gaps += 1;
            }
        }
        if nodes.len() < 3 {
            closed = false;
        }
        Chain { nodes, closed }
    };
    for c0 in 0..n {
        if done[c0] {
            continue;
        }
        if chains[c0].closed {
            done[c0] = true;
            out.push(chains[c0].clone());
            continue;
        }
        // Go back from the start end of c0 to the beginning of its group.
        let mut c = c0;
        let mut entry_end = 2 * c0; // the end through which we would leave backwards
        let mut cyclic = false;
        for _ in 0..n {
            let p = partner[entry_end];
            if p == usize::MAX {
                break;
            }
            if p / 2 == c0 {
                cyclic = true;
                break;
            }
            c = p / 2;
            entry_end = p ^ 1;
        }
        // `c` is the first chain, entered at `entry_end` (its free end unless cyclic).
        let mut seq = vec![];
        let (mut cur, mut start_end) = if cyclic { (c0, 2 * c0) } else { (c, entry_end) };
        for _ in 0..n {
            done[cur] = true;
            seq.push((cur, start_end % 2 == 0));
            let exit = start_end ^ 1;
            let p = partner[exit];
            if p == usize::MAX || done[p / 2] {
                break;
            }
            cur = p / 2;
            start_end = p;
        }
        let closed = cyclic || (seq.len() == 1 && partner[2 * seq[0].0] == 2 * seq[0].0 + 1);
        out.push(emit(seq, closed, &mut gaps));
    }
    (out, gaps)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn circle(n: u32) -> impl Fn(u32) -> DVec2 {
        move |i| {
            let a = std::f64::consts::TAU * i as f64 / n as f64;
            DVec2::new(100.0 * a.cos(), 100.0 * a.sin())
        }
    }

    #[test]
    fn closed_loop_gives_one_closed_chain() {
        let n = 40;
        // Shuffled order of segments.
        let segs: Vec<[u32; 2]> = (0..n).map(|i| ((i * 7) % n, ((i * 7) % n + 1) % n)).map(|(a, b)| [a, b]).collect();
        let (ch, st) = chain_segments(&segs, &circle(n), &ChainConfig::default());
        assert_eq!(ch.len(), 1);
        assert!(ch[0].closed);
        assert_eq!(ch[0].nodes.len(), n as usize);
        assert_eq!(st.gaps_joined, 0);
    }

    #[test]
    fn open_pieces_across_a_small_gap_are_joined() {
        // Two arcs of a circle with a 1-node gap at both ends each: 0..=9 and 11..=29 of 40.
        let segs: Vec<[u32; 2]> = (0..9).chain(11..29).map(|i| [i, i + 1]).collect();
        let pos = |i: u32| DVec2::new(i as f64, 0.0);
        let (ch, st) = chain_segments(&segs, &pos, &ChainConfig { gap_px: 2.5, ..ChainConfig::default() });
        assert_eq!(ch.len(), 1, "{ch:?}");
        assert_eq!(st.gaps_joined, 1);
        assert_eq!(ch[0].nodes.len(), 10 + 19);
    }

    #[test]
    fn junction_goes_straight_on() {
        // A plus sign: horizontal 0-1-2, vertical 3-1-4.
        let pos = |i: u32| {
            [DVec2::new(-1., 0.), DVec2::ZERO, DVec2::new(1., 0.), DVec2::new(0., -1.), DVec2::new(0., 1.)][i as usize]
        };
        let segs = [[0, 1], [1, 3], [1, 2], [4, 1]];
        let (ch, _) = chain_segments(&segs, &pos, &ChainConfig { gap_px: 0.0, ..ChainConfig::default() });
        assert_eq!(ch.len(), 2);
        let mut got: Vec<Vec<u32>> = ch.iter().map(|c| c.nodes.clone()).collect();
        got.sort();
        assert_eq!(got, vec![vec![0, 1, 2], vec![3, 1, 4]]);
    }
}
