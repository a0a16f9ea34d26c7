//! Minimum-cost assignment (the Hungarian method with row and column
//! potentials, O(rows² · cols)): which detection continues which track.

/// For a `rows × cols` cost matrix (row-major, `rows ≤ cols` or not), the
/// column assigned to each row, or None where the row is left over (only
/// when rows > cols). The sum of the chosen costs is the least possible.
///
/// # Panics
/// When `cost.len() != rows * cols`.
pub fn assign(cost: &[f64], rows: usize, cols: usize) -> Vec<Option<usize>> {
    assert_eq!(cost.len(), rows * cols, "cost matrix shape");
    if rows == 0 || cols == 0 {
        return vec![None; rows];
    }
    if rows > cols {
        // Solve the transpose: every column gets a row.
        let t: Vec<f64> = (0..cols * rows)
            .map(|i| cost[(i % rows) * cols + i / rows])
            .collect();
        let by_col = assign(&t, cols, rows);
        let mut out = vec![None; rows];
        for (c, r) in by_col.iter().enumerate() {
            if let Some(r) = r {
                out[*r] = Some(c);
            }
        }
        return out;
    }
    // Potentials u (rows) and v (cols), 1-based with a virtual column 0.
    let (n, m) = (rows, cols);
    let mut u = vec![0.0; n + 1];
    let mut v = vec![0.0; m + 1];
    let mut owner = vec![0usize; m + 1]; // row (1-based) owning each column
    let mut way = vec![0usize; m + 1];
    for i in 1..=n {
        owner[0] = i;
        let mut j0 = 0;
        let mut minv = vec![f64::INFINITY; m + 1];
        let mut used = vec![false; m + 1];
        loop {
            used[j0] = true;
            let i0 = owner[j0];
            let mut delta = f64::INFINITY;
            let mut j1 = 0;
            for j in 1..=m {
                if used[j] {
                    continue;
                }
                let cur = cost[(i0 - 1) * m + (j - 1)] - u[i0] - v[j];
                if cur < minv[j] {
                    minv[j] = cur;
                    way[j] = j0;
                }
                if minv[j] < delta {
                    delta = minv[j];
                    j1 = j;
                }
            }
            for j in 0..=m {
                if used[j] {
                    u[owner[j]] += delta;
                    v[j] -= delta;
                } else {
                    minv[j] -= delta;
                }
            }
            j0 = j1;
            if owner[j0] == 0 {
                break;
            }
        }
        loop {
            let j1 = way[j0];
            owner[j0] = owner[j1];
            j0 = j1;
            if j0 == 0 {
                break;
            }
        }
    }
    let mut out = vec![None; n];
    for j in 1..=m {
        if owner[j] != 0 {
            out[owner[j] - 1] = Some(j - 1);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::assign;

    fn total(cost: &[f64], cols: usize, a: &[Option<usize>]) -> f64 {
        a.iter()
            .enumerate()
            .filter_map(|(r, c)| c.map(|c| cost[r * cols + c]))
            .sum()
    }

    /// The least total over every injective assignment, by trying them all.
    fn brute(cost: &[f64], rows: usize, cols: usize) -> f64 {
        fn go(cost: &[f64], rows: usize, cols: usize, r: usize, used: &mut Vec<bool>) -> f64 {
            if r == rows {
                return 0.0;
            }
            let mut best = f64::INFINITY;
            if rows > cols {
                // A row may stay unassigned when there are too few columns.
                let left = rows - r;
                let free = used.iter().filter(|u| !**u).count();
                if left > free {
                    best = go(cost, rows, cols, r + 1, used);
                }
            }
            for c in 0..cols {
                if !used[c] {
                    used[c] = true;
                    best = best.min(cost[r * cols + c] + go(cost, rows, cols, r + 1, used));
                    used[c] = false;
                }
            }
            best
        }
        go(cost, rows, cols, 0, &mut vec![false; cols])
    }

    #[test]
    fn a_known_three_by_three() {
        let cost = [4.0, 1.0, 3.0, 2.0, 0.0, 5.0, 3.0, 2.0, 2.0];
        assert_eq!(assign(&cost, 3, 3), vec![Some(1), Some(0), Some(2)]);
    }

    #[test]
    fn matches_brute_force_on_random_rectangles() {
        let mut rng = crate::rng::Rng::new(3);
        for rows in 0..6 {
            for cols in 0..6 {
                for _ in 0..20 {
                    let cost: Vec<f64> = (0..rows * cols).map(|_| f64::from(rng.unit())).collect();
                    let a = assign(&cost, rows, cols);
                    assert_eq!(a.len(), rows);
                    let mut seen = std::collections::HashSet::new();
                    assert!(
                        a.iter().flatten().all(|c| seen.insert(*c)),
                        "a column twice"
                    );
                    assert_eq!(a.iter().flatten().count(), rows.min(cols));
                    let (got, want) = (total(&cost, cols, &a), brute(&cost, rows, cols));
                    assert!((got - want).abs() < 1e-9, "{rows}x{cols}: {got} vs {want}");
                }
            }
        }
    }
}
