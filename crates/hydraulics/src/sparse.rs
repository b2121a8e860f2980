//! Sparse LDLᵀ factorisation of the GGA head matrix, with a minimum-degree order and a symbolic
//! pattern computed once per network.
//!
//! Written here rather than taken from a crate: the matrix is tiny for most fluid systems (7
//! unknowns for the booster station) and is refactored tens of thousands of times per simulated
//! half hour, so what matters is a fixed pattern, assembly straight into the factor's storage
//! and no allocation per solve; general sparse crates pay an analysis and allocation per call
//! that costs more than the whole solve at this size (see `benches/solver.rs`). The algorithm is
//! the classic one EPANET uses too (George & Liu): minimum-degree elimination order, symbolic
//! fill, then a left-looking numeric factorisation.

use std::collections::BTreeSet;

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

/// A place in the matrix that assembly adds to, found once.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Slot(usize);

impl SparseLdl {
    /// Analyse the pattern of an n × n symmetric matrix with off-diagonal entries at `edges`
    /// (pairs of distinct unknowns; duplicates allowed).
    pub fn new(n: usize, edges: &[(usize, usize)]) -> Self {
        let mut adj: Vec<BTreeSet<usize>> = vec![BTreeSet::new(); n];
        for &(a, b) in edges {
            if a != b {
                adj[a].insert(b);
                adj[b].insert(a);
            }
        }
        // Elimination game with minimum degree (ties to the lowest index, so the order is
        // deterministic): eliminating a node joins its remaining neighbours into a clique; its
        // neighbours at that moment are exactly its column of L.
        let mut by_degree: BTreeSet<(usize, usize)> = (0..n).map(|i| (adj[i].len(), i)).collect();
        let mut perm = Vec::with_capacity(n);
        let mut columns: Vec<Vec<usize>> = Vec::with_capacity(n);
        while let Some((_, v)) = by_degree.pop_first() {
            let nbrs: Vec<usize> = adj[v].iter().copied().collect();
            for &a in &nbrs {
                by_degree.remove(&(adj[a].len(), a));
                adj[a].remove(&v);
            }
            for (i, &a) in nbrs.iter().enumerate() {
                for &b in &nbrs[i + 1..] {
                    adj[a].insert(b);
                    adj[b].insert(a);
                }
            }
            for &a in &nbrs {
                by_degree.insert((adj[a].len(), a));
            }
            perm.push(v);
            columns.push(nbrs);
        }
        let mut iperm = vec![0; n];
        for (k, &v) in perm.iter().enumerate() {
            iperm[v] = k;
        }
        let mut col_ptr = vec![0];
        let mut row_idx = Vec::new();
        for col in &columns {
            let mut rows: Vec<usize> = col.iter().map(|&v| iperm[v]).collect();
            rows.sort_unstable();
            row_idx.extend(rows);
            col_ptr.push(row_idx.len());
        }
        // Row structure for the left-looking update.
        let mut per_row: Vec<Vec<(usize, usize)>> = vec![Vec::new(); n];
        for k in 0..n {
            for p in col_ptr[k]..col_ptr[k + 1] {
                per_row[row_idx[p]].push((k, p));
            }
        }
        let mut row_ptr = vec![0];
        let (mut row_col, mut row_pos) = (Vec::new(), Vec::new());
        for r in per_row {
            for (k, p) in r {
                row_col.push(k);
                row_pos.push(p);
            }
            row_ptr.push(row_col.len());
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

    /// A[slot] += value.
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

#[cfg(test)]
mod tests {
    use super::*;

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
}
