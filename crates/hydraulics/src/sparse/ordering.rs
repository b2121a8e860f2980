//! Fill-reducing elimination order of a symmetric pattern: approximate minimum degree (AMD,
//! Amestoy, Davis & Duff, SIAM J. Matrix Anal. Appl. 17(4), 1996) on the quotient graph.
//!
//! Eliminating unknown p of a symmetric positive definite matrix joins its remaining neighbours
//! into a clique, the pattern of column p of L; minimum degree eliminates next the unknown with
//! the fewest remaining neighbours. Forming those cliques explicitly costs O(Σ deg²) edge
//! insertions; the quotient graph instead keeps each eliminated unknown as an *element* e whose
//! member list L_e stands for the clique, and an unknown's neighbours are its remaining original
//! neighbours A_i plus the members of its elements E_i. Three refinements keep the work near
//! O(nnz(L)):
//! - the degree of each unknown i ∈ L_p after eliminating p is not counted exactly but bounded
//!   (the AMD bound, in weights):
//!   d_i ≤ min(n_left − |i|, d_i,old + |L_p \ i|, |A_i \ i| + |L_p \ i| + Σ_{e ∈ E_i \ p} |L_e \ L_p|);
//! - unknowns of L_p with the same neighbours are merged into one supervariable, eliminated
//!   together (mass elimination), and an element wholly inside L_p is absorbed into p;
//! - an unknown with more than max(16, 10 √n) neighbours (a hub) is left out and ordered last.
//!
//! Variables wait in one list per degree, the last one in taken first among equals (as in
//! SuiteSparse's AMD); the order depends only on the pattern's neighbour lists, so the same
//! network always gets the same order.

use std::collections::BTreeSet;

/// What a node of the quotient graph is now.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Role {
    /// An unknown still to eliminate, standing for its supervariable.
    Variable,
    /// An unknown merged into another one's supervariable.
    Merged,
    /// An eliminated unknown whose clique still counts.
    Element,
    /// An eliminated unknown whose clique lies inside a later element.
    Absorbed,
    /// An unknown with too many neighbours, left out of the graph and eliminated last.
    Dense,
}

/// The quotient graph during elimination.
struct QuotientGraph {
    role: Vec<Role>,
    /// Variables: unknowns in the supervariable (1 for a single unknown, 0 once merged).
    weight: Vec<usize>,
    /// Variables: approximate external degree (weighted count of neighbours).
    degree: Vec<usize>,
    /// Variables: remaining original neighbours A_i (stale entries pruned lazily).
    variables: Vec<Vec<usize>>,
    /// Variables: adjacent elements E_i.
    elements: Vec<Vec<usize>>,
    /// Elements: member variables L_e (merged ones skipped lazily), and their total weight.
    members: Vec<Vec<usize>>,
    member_weight: Vec<usize>,
    /// Variables: the unknowns merged into them, eliminated right after them.
    merged: Vec<Vec<usize>>,
    /// Elements: |L_e \ L_p| for the current pivot p, valid where `outside_mark` is current.
    outside: Vec<usize>,
    outside_mark: Vec<usize>,
    /// Membership of the current pivot's L_p (a stamp per pivot).
    in_pivot: Vec<usize>,
    /// Neighbours of the variable being compared with others (a stamp per comparison).
    compared: Vec<usize>,
    stamp: usize,
    /// Variables by degree: the next pivot is one of least degree.
    queue: DegreeLists,
    /// Scratch for the supervariable search: (hash, variable) of the pivot's members.
    keyed: Vec<(usize, usize)>,
}

/// Exact minimum-degree order of the n × n symmetric pattern with neighbour lists `neighbours`
/// (sorted, without duplicates or the diagonal), by the elimination game: eliminating an
/// unknown joins its remaining neighbours into a clique, and the next one eliminated is one of
/// fewest remaining neighbours, ties to the lowest index. O(n · fill · log n): the order of the
/// small plants (below [`super::APPROXIMATE_FROM`] unknowns), where it costs little.
pub(super) fn minimum_degree(neighbours: &[Vec<usize>]) -> Vec<usize> {
    let mut adjacent: Vec<BTreeSet<usize>> = neighbours.iter().map(|list| list.iter().copied().collect()).collect();
    let mut by_degree: BTreeSet<(usize, usize)> = adjacent.iter().enumerate().map(|(i, a)| (a.len(), i)).collect();
    let mut order = Vec::with_capacity(neighbours.len());
    while let Some((_, v)) = by_degree.pop_first() {
        let clique: Vec<usize> = adjacent[v].iter().copied().collect();
        for &a in &clique {
            by_degree.remove(&(adjacent[a].len(), a));
            adjacent[a].remove(&v);
        }
        for (i, &a) in clique.iter().enumerate() {
            for &b in &clique[i + 1..] {
                adjacent[a].insert(b);
                adjacent[b].insert(a);
            }
        }
        for &a in &clique {
            by_degree.insert((adjacent[a].len(), a));
        }
        order.push(v);
    }
    order
}

/// Approximate-minimum-degree order of the n × n symmetric pattern with neighbour lists
/// `neighbours` (sorted, without duplicates or the diagonal): `order[k]` is the unknown
/// eliminated k-th.
pub(super) fn approximate_minimum_degree(neighbours: &[Vec<usize>]) -> Vec<usize> {
    let n = neighbours.len();
    // Unknowns with more neighbours than this are dense (as SuiteSparse's AMD, 10 √n): they
    // are left out of the graph and ordered last, in index order, for their rows would fill
    // anyway and every elimination next to them would rescan their long lists.
    let dense_above = DENSE_MINIMUM.max((10.0 * (n as f64).sqrt()) as usize);
    let dense: Vec<bool> = neighbours.iter().map(|list| list.len() > dense_above).collect();
    let variables: Vec<Vec<usize>> = neighbours
        .iter()
        .zip(&dense)
        .map(|(list, &d)| if d { Vec::new() } else { list.iter().copied().filter(|&v| !dense[v]).collect() })
        .collect();
    let mut queue = DegreeLists::new(n);
    for i in (0..n).filter(|&i| !dense[i]) {
        queue.insert(i, variables[i].len());
    }
    let mut graph = QuotientGraph {
        role: dense.iter().map(|&d| if d { Role::Dense } else { Role::Variable }).collect(),
        weight: vec![1; n],
        degree: variables.iter().map(Vec::len).collect(),
        variables,
        elements: vec![Vec::new(); n],
        members: vec![Vec::new(); n],
        member_weight: vec![0; n],
        merged: vec![Vec::new(); n],
        outside: vec![0; n],
        outside_mark: vec![0; n],
        in_pivot: vec![0; n],
        compared: vec![0; n],
        stamp: 0,
        queue,
        keyed: Vec::new(),
    };
    let mut order = Vec::with_capacity(n);
    let mut left = dense.iter().filter(|&&d| !d).count();
    while let Some(p) = graph.queue.pop_least() {
        order.push(p);
        order.append(&mut graph.merged[p]);
        left -= graph.weight[p];
        graph.eliminate(p, left);
    }
    order.extend((0..n).filter(|&i| dense[i]));
    order
}

/// Fewest neighbours above which an unknown can count as dense, for small matrices where
/// 10 √n is small.
const DENSE_MINIMUM: usize = 16;

impl QuotientGraph {
    /// Eliminate pivot p (a variable just taken off the queue): p becomes an element whose
    /// members are its variables' union, the degrees of those members are bounded anew, and
    /// indistinguishable members are merged. `left` is the weight not yet eliminated.
    fn eliminate(&mut self, p: usize, left: usize) {
        self.stamp += 1;
        let stamp = self.stamp;
        self.role[p] = Role::Element;
        // L_p: p's variables and the members of its elements, which p absorbs.
        let mut pivot_members = Vec::new();
        let mut pivot_weight = 0;
        let variables = std::mem::take(&mut self.variables[p]);
        let elements = std::mem::take(&mut self.elements[p]);
        let from_elements = elements.iter().filter(|&&e| self.role[e] == Role::Element).flat_map(|&e| &self.members[e]);
        for &v in variables.iter().chain(from_elements) {
            if self.role[v] == Role::Variable && self.in_pivot[v] != stamp {
                self.in_pivot[v] = stamp;
                pivot_weight += self.weight[v];
                pivot_members.push(v);
            }
        }
        for &e in &elements {
            if self.role[e] == Role::Element {
                self.role[e] = Role::Absorbed;
                self.members[e] = Vec::new();
            }
        }
        // |L_e \ L_p| for every element met through L_p; an element found wholly inside L_p
        // is absorbed into p (aggressive absorption).
        for &i in &pivot_members {
            self.queue.remove(i, self.degree[i]);
            for &e in &self.elements[i] {
                if self.role[e] != Role::Element {
                    continue;
                }
                if self.outside_mark[e] != stamp {
                    self.outside_mark[e] = stamp;
                    self.outside[e] = self.member_weight[e];
                }
                self.outside[e] -= self.weight[i];
            }
        }
        for &i in &pivot_members {
            for &e in &self.elements[i] {
                if self.role[e] == Role::Element && self.outside[e] == 0 {
                    self.role[e] = Role::Absorbed;
                    self.members[e] = Vec::new();
                }
            }
        }
        // Prune every member's lists and bound its degree.
        for &i in &pivot_members {
            let role = &self.role;
            let in_pivot = &self.in_pivot;
            self.elements[i].retain(|&e| role[e] == Role::Element);
            self.variables[i].retain(|&v| role[v] == Role::Variable && in_pivot[v] != stamp);
            let external = pivot_weight - self.weight[i];
            let through_variables: usize = self.variables[i].iter().map(|&v| self.weight[v]).sum();
            let through_elements: usize = self.elements[i].iter().map(|&e| self.outside[e]).sum();
            let bound = through_variables + external + through_elements;
            self.degree[i] = bound.min(self.degree[i] + external).min(left - self.weight[i]);
            self.elements[i].push(p);
        }
        self.merge_indistinguishable(&pivot_members);
        for &i in &pivot_members {
            if self.role[i] == Role::Variable {
                self.queue.insert(i, self.degree[i]);
            }
        }
        self.members[p] = pivot_members;
        self.member_weight[p] = pivot_weight;
    }

    /// Merge the members of L_p that have the same elements and variables (found by a hash of
    /// their lists, then compared): the lowest index of each group keeps the supervariable.
    fn merge_indistinguishable(&mut self, pivot_members: &[usize]) {
        let hash = |g: &Self, i: usize| -> usize {
            g.elements[i].iter().chain(&g.variables[i]).fold(0usize, |h, &x| h.wrapping_add(x))
        };
        let mut keyed = std::mem::take(&mut self.keyed);
        keyed.clear();
        keyed.extend(pivot_members.iter().map(|&i| (hash(self, i), i)));
        keyed.sort_unstable();
        let mut start = 0;
        while start < keyed.len() {
            let end = start + keyed[start..].iter().take_while(|k| k.0 == keyed[start].0).count();
            for a in start..end {
                let i = keyed[a].1;
                if self.role[i] != Role::Variable {
                    continue;
                }
                for &(_, j) in &keyed[a + 1..end] {
                    if self.role[j] == Role::Variable && self.same_neighbours(i, j) {
                        self.absorb_variable(i, j);
                    }
                }
            }
            start = end;
        }
        self.keyed = keyed;
    }

    /// Whether variables i and j have the same element and variable lists (as sets; neither
    /// list holds duplicates).
    fn same_neighbours(&mut self, i: usize, j: usize) -> bool {
        if self.elements[i].len() != self.elements[j].len() || self.variables[i].len() != self.variables[j].len() {
            return false;
        }
        self.stamp += 1;
        let stamp = self.stamp;
        for &x in self.elements[i].iter().chain(&self.variables[i]) {
            self.compared[x] = stamp;
        }
        self.elements[j].iter().chain(&self.variables[j]).all(|&x| self.compared[x] == stamp)
    }

    /// Merge variable j into i's supervariable.
    fn absorb_variable(&mut self, i: usize, j: usize) {
        let wj = self.weight[j];
        self.weight[i] += wj;
        self.degree[i] = self.degree[i].saturating_sub(wj);
        self.weight[j] = 0;
        self.role[j] = Role::Merged;
        self.merged[i].push(j);
        let mut tail = std::mem::take(&mut self.merged[j]);
        self.merged[i].append(&mut tail);
        self.elements[j] = Vec::new();
        self.variables[j] = Vec::new();
    }
}

/// Doubly linked lists of variables, one per degree (0 to n − 1), with the least non-empty
/// degree tracked: O(1) insertion and removal, and amortised O(1) to find the next pivot.
struct DegreeLists {
    head: Vec<usize>,
    next: Vec<usize>,
    previous: Vec<usize>,
    least: usize,
}

impl DegreeLists {
    const NONE: usize = usize::MAX;

    /// Empty lists for degrees 0 to n − 1.
    fn new(n: usize) -> Self {
        DegreeLists { head: vec![Self::NONE; n], next: vec![Self::NONE; n], previous: vec![Self::NONE; n], least: 0 }
    }

    fn insert(&mut self, i: usize, degree: usize) {
        let first = self.head[degree];
        (self.next[i], self.previous[i]) = (first, Self::NONE);
        if first != Self::NONE {
            self.previous[first] = i;
        }
        self.head[degree] = i;
        self.least = self.least.min(degree);
    }

    /// Take variable i, of degree `degree`, out of its list.
    fn remove(&mut self, i: usize, degree: usize) {
        let (before, after) = (self.previous[i], self.next[i]);
        if before == Self::NONE {
            self.head[degree] = after;
        } else {
            self.next[before] = after;
        }
        if after != Self::NONE {
            self.previous[after] = before;
        }
    }

    /// Take out and return a variable of least degree; `None` once all are eliminated.
    fn pop_least(&mut self) -> Option<usize> {
        while *self.head.get(self.least)? == Self::NONE {
            self.least += 1;
        }
        let i = self.head[self.least];
        self.remove(i, self.least);
        Some(i)
    }
}
