//! Sparse LDLᵀ factorisation of the GGA head matrix, with a fill-reducing order and a symbolic
//! pattern computed once per network.
//!
//! Written here rather than taken from a crate: the matrix is tiny for most fluid systems (12
//! unknowns for the booster station) and is refactored tens of thousands of times per simulated
//! half hour, so what matters is a fixed pattern, assembly straight into the factor's storage
//! and no allocation per solve. On large networks (1,000 to 20,000 junctions, `benches/sparse.rs`
//! and docs/hydraulics.md, "The linear solver") the numeric factor and solve here are as fast as
//! faer 0.24's sparse LDLᵀ with a reused symbolic analysis, and faster on tree-like networks.
//! The algorithm is the classic one EPANET uses too (George & Liu): a minimum-degree
//! elimination order (`sparse/ordering.rs`: exact below [`APPROXIMATE_FROM`] unknowns, the
//! approximate minimum degree from there on), the symbolic fill from the elimination tree, then
//! a left-looking numeric factorisation.

mod ordering;

use ordering::{approximate_minimum_degree, minimum_degree};

/// Unknowns from which the elimination order is the approximate minimum degree: below, the exact
/// minimum degree, whose analysis costs little there (under 0.5 ms at 1,000 unknowns of a tree)
/// and whose order the small plants (the booster station, generated buildings, the test
/// networks) have always been solved in, so that their numbers stay the same to the last bit.
/// On a 10,000-junction mesh the approximate order has 11 % less fill and analyses in 12 ms
/// instead of 0.25 s (docs/hydraulics.md, "The linear solver").
pub const APPROXIMATE_FROM: usize = 1_000;

/// Symmetric positive definite matrix with a fixed sparsity pattern, and its LDLᵀ factor.
#[derive(Debug, Clone)]
pub struct SparseLdl {
    n: usize,
    /// `perm[k]` = original index of the k-th eliminated unknown.
    perm: Vec<usize>,
    /// `iperm[i]` = elimination position of original unknown i.
    iperm: Vec<usize>,
    /// Strictly lower pattern of L by column (elimination order), rows sorted.
    col_ptr: Vec<usize>,
    row_idx: Vec<usize>,
    /// For each row j: the columns k < j with L_jk ≠ 0 and the position of L_jk.
    row_ptr: Vec<usize>,
    row_pos: Vec<usize>,
    row_col: Vec<usize>,
    /// The assembled matrix A on the factor's pattern: the diagonal (n entries), the strictly
    /// lower part (in the order of `row_idx`), then one scratch entry that [`Slot`]s of
    /// entries outside the matrix point to, so that assembly needs no branch.
    a: Vec<f64>,
    /// The factor: unit lower L (strict part) and D.
    l: Vec<f64>,
    d: Vec<f64>,
    work: Vec<f64>,
}

/// Which minimum-degree order an analysis takes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Order {
    Exact,
    Approximate,
}

/// A place in the matrix that assembly adds to, found once.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Slot(usize);

impl SparseLdl {
    /// Analyse the pattern of an n × n symmetric matrix with off-diagonal entries at `edges`
    /// (pairs of distinct unknowns; duplicates allowed), in the order for its size
    /// ([`APPROXIMATE_FROM`]).
    pub fn new(n: usize, edges: &[(usize, usize)]) -> Self {
        let order = if n >= APPROXIMATE_FROM { Order::Approximate } else { Order::Exact };
        Self::analyse(n, edges, order)
    }

    fn analyse(n: usize, edges: &[(usize, usize)], order: Order) -> Self {
        let mut neighbours: Vec<Vec<usize>> = vec![Vec::new(); n];
        for &(a, b) in edges {
            if a != b {
                neighbours[a].push(b);
                neighbours[b].push(a);
            }
        }
        for list in &mut neighbours {
            list.sort_unstable();
            list.dedup();
        }
        let perm = match order {
            Order::Exact => minimum_degree(&neighbours),
            Order::Approximate => approximate_minimum_degree(&neighbours),
        };
        let mut iperm = vec![0; n];
        for (k, &v) in perm.iter().enumerate() {
            iperm[v] = k;
        }
        let (col_ptr, row_idx) = symbolic_factor(&neighbours, &perm, &iperm);
        // Row structure for the left-looking update: a counting sort of L's entries by row,
        // columns in increasing order within each row.
        let mut row_ptr = vec![0; n + 1];
        for &i in &row_idx {
            row_ptr[i + 1] += 1;
        }
        for i in 0..n {
            row_ptr[i + 1] += row_ptr[i];
        }
        let mut next = row_ptr.clone();
        let (mut row_col, mut row_pos) = (vec![0; row_idx.len()], vec![0; row_idx.len()]);
        for k in 0..n {
            for p in col_ptr[k]..col_ptr[k + 1] {
                let at = &mut next[row_idx[p]];
                (row_col[*at], row_pos[*at]) = (k, p);
                *at += 1;
            }
        }
        let nnz = row_idx.len();
        SparseLdl {
            n,
            perm,
            iperm,
            col_ptr,
            row_idx,
            row_ptr,
            row_pos,
            row_col,
            a: vec![0.0; n + nnz + 1],
            l: vec![0.0; nnz],
            d: vec![0.0; n],
            work: vec![0.0; n],
        }
    }

    /// Number of unknowns.
    pub fn len(&self) -> usize {
        self.n
    }

    /// Whether the matrix has no unknowns.
    pub fn is_empty(&self) -> bool {
        self.n == 0
    }

    /// Entries of L below the diagonal (fill included).
    pub fn factor_nonzeros(&self) -> usize {
        self.row_idx.len()
    }

    /// The slot of entry (i, j) in original numbering; `None` if it is not in the pattern.
    pub fn slot(&self, i: usize, j: usize) -> Option<Slot> {
        if i == j {
            return Some(Slot(self.iperm[i]));
        }
        let (a, b) = (self.iperm[i], self.iperm[j]);
        let (row, col) = if a > b { (a, b) } else { (b, a) };
        let range = self.col_ptr[col]..self.col_ptr[col + 1];
        self.row_idx[range.clone()].binary_search(&row).ok().map(|p| Slot(self.n + range.start + p))
    }

    /// A slot outside the matrix: adding to it changes nothing.
    pub fn nowhere(&self) -> Slot {
        Slot(self.a.len() - 1)
    }

    /// Set A to zero before assembly.
    pub fn clear(&mut self) {
        self.a.fill(0.0);
    }

    /// `A[slot] += value`.
    #[inline]
    pub fn add(&mut self, slot: Slot, value: f64) {
        self.a[slot.0] += value;
    }

    /// Factor A = L D Lᵀ. Returns the original index of the first unknown whose pivot is not
    /// positive (A not positive definite) as an error.
    pub fn factor(&mut self) -> Result<(), usize> {
        for j in 0..self.n {
            for p in self.col_ptr[j]..self.col_ptr[j + 1] {
                self.work[self.row_idx[p]] = self.a[self.n + p];
            }
            let mut dj = self.a[j];
            for r in self.row_ptr[j]..self.row_ptr[j + 1] {
                let (k, pos) = (self.row_col[r], self.row_pos[r]);
                let ljk = self.l[pos];
                let t = ljk * self.d[k];
                dj -= ljk * t;
                // Rows of column k after j (sorted), i.e. the entries L_ik with i > j.
                for p in pos + 1..self.col_ptr[k + 1] {
                    self.work[self.row_idx[p]] -= self.l[p] * t;
                }
            }
            if dj.is_nan() || dj <= 0.0 || dj.is_infinite() {
                return Err(self.perm[j]);
            }
            self.d[j] = dj;
            for p in self.col_ptr[j]..self.col_ptr[j + 1] {
                let i = self.row_idx[p];
                self.l[p] = self.work[i] / dj;
                self.work[i] = 0.0;
            }
        }
        Ok(())
    }

    /// Solve A x = b with the current factor; `b` (original numbering) is overwritten by x.
    pub fn solve(&mut self, b: &mut [f64]) {
        let y = &mut self.work;
        for k in 0..self.n {
            y[k] = b[self.perm[k]];
        }
        for j in 0..self.n {
            let yj = y[j];
            for p in self.col_ptr[j]..self.col_ptr[j + 1] {
                y[self.row_idx[p]] -= self.l[p] * yj;
            }
        }
        for (yj, dj) in y.iter_mut().zip(&self.d) {
            *yj /= dj;
        }
        for j in (0..self.n).rev() {
            let mut s = y[j];
            for p in self.col_ptr[j]..self.col_ptr[j + 1] {
                s -= self.l[p] * y[self.row_idx[p]];
            }
            y[j] = s;
        }
        for k in 0..self.n {
            b[self.perm[k]] = y[k];
            y[k] = 0.0;
        }
    }
}

/// The pattern of L (strictly lower, by column in elimination order, rows sorted) for the
/// elimination order `perm` of the pattern `neighbours`, as (column pointers, row indices).
///
/// Column j of L holds the rows i > j where A_ij ≠ 0, and the rows below j of every column c
/// whose first row below the diagonal is j (c's parent in the elimination tree): eliminating
/// c passes its pattern on to its parent, and to no other column. O(nnz(L) log) in all.
fn symbolic_factor(neighbours: &[Vec<usize>], perm: &[usize], iperm: &[usize]) -> (Vec<usize>, Vec<usize>) {
    let n = perm.len();
    let mut col_ptr = Vec::with_capacity(n + 1);
    col_ptr.push(0);
    let mut row_idx = Vec::new();
    // Children of each column in the elimination tree, as linked lists.
    let (mut first_child, mut next_sibling) = (vec![usize::MAX; n], vec![usize::MAX; n]);
    // `seen[i] == j + 1`: row i is already in column j.
    let mut seen = vec![0; n];
    for j in 0..n {
        let start = row_idx.len();
        let original_rows = neighbours[perm[j]].iter().map(|&v| iperm[v]);
        let mut child = first_child[j];
        while child != usize::MAX {
            let inherited = col_ptr[child] + 1..col_ptr[child + 1];
            child = next_sibling[child];
            for p in inherited {
                let i = row_idx[p];
                if seen[i] != j + 1 {
                    seen[i] = j + 1;
                    row_idx.push(i);
                }
            }
        }
        for i in original_rows {
            if i > j && seen[i] != j + 1 {
                seen[i] = j + 1;
                row_idx.push(i);
            }
        }
        row_idx[start..].sort_unstable();
        if let Some(&parent) = row_idx.get(start) {
            next_sibling[j] = first_child[parent];
            first_child[parent] = j;
        }
        col_ptr.push(row_idx.len());
    }
    (col_ptr, row_idx)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// A dense reference: the Laplacian-plus-diagonal of a graph.
    fn assemble(ldl: &mut SparseLdl, n: usize, edges: &[(usize, usize, f64)], diag: &[f64]) -> Vec<Vec<f64>> {
        let mut dense = vec![vec![0.0; n]; n];
        ldl.clear();
        for &(a, b, w) in edges {
            for (i, j, v) in [(a, a, w), (b, b, w), (a, b, -w)] {
                let s = ldl.slot(i, j).expect("in pattern");
                ldl.add(s, v);
            }
            dense[a][a] += w;
            dense[b][b] += w;
            dense[a][b] -= w;
            dense[b][a] -= w;
        }
        for (i, &d) in diag.iter().enumerate() {
            let s = ldl.slot(i, i).unwrap();
            ldl.add(s, d);
            dense[i][i] += d;
        }
        dense
    }

    #[test]
    fn solves_a_grid_laplacian_with_fill() {
        // 5 × 5 grid with loops: fill-in is needed.
        let side = 5;
        let n = side * side;
        let mut edges = Vec::new();
        for r in 0..side {
            for c in 0..side {
                let i = r * side + c;
                if c + 1 < side {
                    edges.push((i, i + 1, 1.0 + (i % 3) as f64));
                }
                if r + 1 < side {
                    edges.push((i, i + side, 0.5 + (i % 5) as f64));
                }
            }
        }
        let pattern: Vec<(usize, usize)> = edges.iter().map(|&(a, b, _)| (a, b)).collect();
        let mut ldl = SparseLdl::new(n, &pattern);
        assert!(ldl.factor_nonzeros() > edges.len(), "a grid needs fill");
        let diag: Vec<f64> = (0..n).map(|i| if i == 0 { 2.0 } else { 0.01 * i as f64 }).collect();
        let dense = assemble(&mut ldl, n, &edges, &diag);
        ldl.factor().expect("SPD");
        let b: Vec<f64> = (0..n).map(|i| (i as f64 * 0.7).sin()).collect();
        let mut x = b.clone();
        ldl.solve(&mut x);
        for i in 0..n {
            let ax: f64 = (0..n).map(|j| dense[i][j] * x[j]).sum();
            assert!((ax - b[i]).abs() < 1e-10, "row {i}: {ax} vs {}", b[i]);
        }
    }

    #[test]
    fn reports_a_matrix_that_is_not_positive_definite() {
        let mut ldl = SparseLdl::new(2, &[(0, 1)]);
        let edges = [(0, 1, 1.0)];
        assemble(&mut ldl, 2, &edges, &[0.0, 0.0]); // a pure Laplacian is singular
        assert!(ldl.factor().is_err());
    }

    /// A random connected-or-not pattern: n unknowns, links as index pairs (self-links and
    /// duplicates included, which the analysis must ignore), conductances in [0.5, 2), and a
    /// positive diagonal (each unknown's link to a fixed head) in [0.01, 1).
    fn random_system() -> impl Strategy<Value = (usize, Vec<(usize, usize, f64)>, Vec<f64>)> {
        (1usize..80).prop_flat_map(|n| {
            let edges = prop::collection::vec((0..n, 0..n, 0.5f64..2.0), 0..4 * n);
            let diag = prop::collection::vec(0.01f64..1.0, n);
            (Just(n), edges, diag)
        })
    }

    proptest! {
        #[test]
        fn factor_solves_random_spd_systems_on_random_patterns(
            (n, edges, diag) in random_system(),
            seed in 0u64..1000,
            approximate: bool,
        ) {
            let edges: Vec<(usize, usize, f64)> = edges.into_iter().filter(|&(a, b, _)| a != b).collect();
            let pattern: Vec<(usize, usize)> = edges.iter().map(|&(a, b, _)| (a, b)).collect();
            let order = if approximate { Order::Approximate } else { Order::Exact };
            let mut ldl = SparseLdl::analyse(n, &pattern, order);
            let dense = assemble(&mut ldl, n, &edges, &diag);
            prop_assert!(ldl.factor().is_ok());
            let b: Vec<f64> = (0..n).map(|i| ((i as u64 * 7919 + seed) as f64 * 0.37).sin()).collect();
            let mut x = b.clone();
            ldl.solve(&mut x);
            let norm = |v: &[f64]| v.iter().map(|x| x * x).sum::<f64>().sqrt();
            let residual: Vec<f64> =
                (0..n).map(|i| (0..n).map(|j| dense[i][j] * x[j]).sum::<f64>() - b[i]).collect();
            prop_assert!(norm(&residual) <= 1e-10 * norm(&b), "|Ax - b| = {:e}, |b| = {:e}", norm(&residual), norm(&b));
        }
    }

    #[test]
    fn the_order_depends_only_on_the_pattern() {
        // A 12 × 12 mesh with a few cross links, given twice: in order, then reversed, every
        // link written both ways round and once more.
        let side = 12;
        let mut edges = Vec::new();
        for i in 0..side * side {
            if i % side + 1 < side {
                edges.push((i, i + 1));
            }
            if i + side < side * side {
                edges.push((i, i + side));
            }
            if i % 7 == 3 && i + side + 1 < side * side {
                edges.push((i, i + side + 1));
            }
        }
        let mut shuffled: Vec<(usize, usize)> = edges.iter().rev().flat_map(|&(a, b)| [(b, a), (a, b)]).collect();
        shuffled.push((5, 5));
        // Fill against the natural (row by row, banded) order of the same mesh.
        let mut neighbours = vec![Vec::new(); side * side];
        for &(a, b) in &edges {
            neighbours[a].push(b);
            neighbours[b].push(a);
        }
        let natural: Vec<usize> = (0..side * side).collect();
        let (_, banded) = symbolic_factor(&neighbours, &natural, &natural);
        for order in [Order::Exact, Order::Approximate] {
            let first = SparseLdl::analyse(side * side, &edges, order);
            let second = SparseLdl::analyse(side * side, &shuffled, order);
            assert_eq!(first.perm, second.perm);
            assert_eq!(first.row_idx, second.row_idx);
            let mut sorted = first.perm.clone();
            sorted.sort_unstable();
            assert_eq!(sorted, (0..side * side).collect::<Vec<_>>(), "the order is a permutation");
            let ratio = first.factor_nonzeros() as f64 / banded.len() as f64;
            assert!(ratio < 0.6, "{order:?}: fill {} vs banded {}", first.factor_nonzeros(), banded.len());
        }
    }

    #[test]
    fn a_hub_linked_to_every_junction_is_eliminated_last_without_fill() {
        // A star of 5,000 junctions around junction 17, and a short path among the leaves.
        let n = 5000;
        let hub = 17;
        let mut edges: Vec<(usize, usize)> = (0..n).filter(|&i| i != hub).map(|i| (hub, i)).collect();
        edges.extend([(1, 2), (2, 3)]);
        let ldl = SparseLdl::new(n, &edges);
        assert_eq!(ldl.perm.last(), Some(&hub));
        // Each leaf's column holds the hub only, the path's first columns one more entry each.
        assert_eq!(ldl.factor_nonzeros(), n - 1 + 2);
    }
}
