//! Decomposition: robots whose kept space-time cells can never interact form separate QUBOs.
//!
//! Two robots interact when one may be on a cell at step `t` and the other on the same cell at
//! step `t - 1`, `t` or `t + 1` (a vertex conflict needs the same step, a swap needs the cell
//! taken at consecutive steps). Union-find over those shared cells gives the components; the
//! hard constraints of different components never touch, so they can be solved independently.

use crate::mapf::RobotDomain;
use std::collections::HashMap;

/// Components as sorted robot indices, ordered by their smallest robot (deterministic).
pub fn components(domains: &[RobotDomain], cell_count: usize) -> Vec<Vec<usize>> {
    let mut uf = UnionFind::new(domains.len());
    let key = |t: usize, c: usize| t * cell_count + c;
    let mut owner: HashMap<usize, usize> = HashMap::new();
    for (r, d) in domains.iter().enumerate() {
        for (t, layer) in d.layers.iter().enumerate() {
            for &c in layer {
                match owner.entry(key(t, c)) {
                    std::collections::hash_map::Entry::Occupied(o) => uf.union(r, *o.get()),
                    std::collections::hash_map::Entry::Vacant(v) => {
                        v.insert(r);
                    }
                }
            }
        }
    }
    for (r, d) in domains.iter().enumerate() {
        for (t, layer) in d.layers.iter().enumerate() {
            for &c in layer {
                if let Some(&o) = owner.get(&key(t + 1, c)) {
                    uf.union(r, o);
                }
            }
        }
    }
    let mut groups: Vec<Vec<usize>> = Vec::new();
    let mut slot: HashMap<usize, usize> = HashMap::new();
    for r in 0..domains.len() {
        let root = uf.find(r);
        let i = *slot.entry(root).or_insert_with(|| {
            groups.push(Vec::new());
            groups.len() - 1
        });
        groups[i].push(r);
    }
    groups
}

struct UnionFind {
    parent: Vec<usize>,
}

impl UnionFind {
    fn new(n: usize) -> Self {
        UnionFind { parent: (0..n).collect() }
    }

    fn find(&mut self, mut i: usize) -> usize {
        while self.parent[i] != i {
            self.parent[i] = self.parent[self.parent[i]];
            i = self.parent[i];
        }
        i
    }

    fn union(&mut self, a: usize, b: usize) {
        let (ra, rb) = (self.find(a), self.find(b));
        if ra != rb {
            // the smaller index becomes the root, so results do not depend on visiting order
            let (lo, hi) = if ra < rb { (ra, rb) } else { (rb, ra) };
            self.parent[hi] = lo;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn domain(layers: Vec<Vec<usize>>) -> RobotDomain {
        RobotDomain { start: layers[0][0], goal: 0, layers }
    }

    #[test]
    fn far_apart_robots_split_and_consecutive_steps_join() {
        let a = domain(vec![vec![0], vec![1]]);
        let b = domain(vec![vec![50], vec![51]]);
        let c = domain(vec![vec![2], vec![1]]); // same cell as a at step 1
        let d = domain(vec![vec![60], vec![51]]); // no shared step with b... b has 51 at step 1 too
        let e = domain(vec![vec![1], vec![9]]); // takes a's step-1 cell at step 0: swap-capable
        let groups = components(&[a, b, c, d, e], 100);
        assert_eq!(groups, vec![vec![0, 2, 4], vec![1, 3]]);
    }
}
