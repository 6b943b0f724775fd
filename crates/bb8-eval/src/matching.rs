//! Greedy matching of estimates to ground-truth instances, as `bop_toolkit`'s
//! `pose_matching.match_poses`.
//!
//! Estimates are taken in order of decreasing score. Each takes, among the
//! valid, not yet matched ground-truth instances, the one with the lowest
//! error, provided that every element of its error is strictly below the
//! threshold (and, against the best so far, strictly below the best's
//! elements). Each estimate and each instance is matched at most once.

/// Up to two error elements (`rete` has two: degrees and millimetres).
pub(crate) type ErrorVec = [f64; 2];

/// One estimate's errors: `(gt_id, error)` for the image's instances of its
/// object, `gt_id` ascending.
pub(crate) type Candidates = Vec<(usize, ErrorVec)>;

/// Matches `estimates` (decreasing score, ties in file order) against the
/// image's instances; `n_elems` (1 or 2) elements of each error are compared
/// with `threshold`. `valid[gt_id]` says which instances may be matched.
/// Returns the matched instance ids.
pub(crate) fn match_greedy(
    estimates: &[Candidates],
    n_elems: usize,
    threshold: &ErrorVec,
    valid: &[bool],
) -> Vec<usize> {
    let mut matched: Vec<usize> = Vec::new();
    for cands in estimates {
        let mut best: Option<usize> = None;
        let mut best_error = *threshold;
        for (gt_id, error) in cands {
            let is_valid = valid.get(*gt_id).copied().unwrap_or(false);
            if !is_valid || matched.contains(gt_id) {
                continue;
            }
            if (0..n_elems).all(|i| error[i] < best_error[i]) {
                best = Some(*gt_id);
                best_error = *error;
            }
        }
        if let Some(gt_id) = best {
            matched.push(gt_id);
        }
    }
    matched
}

/// Which instances of an image are valid for its targets, with BOP19's
/// `visib_gt_min = −1`: for each target object the `inst_count` most
/// visible instances (decreasing `visib_fract`, ties by instance order), as
/// `eval_calc_scores.py` builds `scene_gt_valid`.
pub(crate) fn valid_instances(
    gt_obj_ids: &[u32],
    visib_fract: &[f64],
    inst_count_of: impl Fn(u32) -> Option<u32>,
) -> Vec<bool> {
    let mut order: Vec<usize> = (0..gt_obj_ids.len()).collect();
    // Stable sort, as Python's sorted(..., reverse=True).
    order.sort_by(|&a, &b| {
        visib_fract[b]
            .partial_cmp(&visib_fract[a])
            .unwrap_or(std::cmp::Ordering::Equal)
    });
    let mut left: std::collections::BTreeMap<u32, u32> = std::collections::BTreeMap::new();
    let mut valid = vec![false; gt_obj_ids.len()];
    for gt_id in order {
        let obj = gt_obj_ids[gt_id];
        let remaining = left
            .entry(obj)
            .or_insert_with(|| inst_count_of(obj).unwrap_or(0));
        if *remaining > 0 {
            valid[gt_id] = true;
            *remaining -= 1;
        }
    }
    valid
}

#[cfg(test)]
mod tests {
    use super::*;

    const TH: ErrorVec = [0.5, f64::INFINITY];

    #[test]
    fn higher_score_takes_its_best_instance_first() {
        // Estimate 0 (higher score) is close to both; it takes instance 1
        // (lower error). Estimate 1 is then left with instance 0.
        let ests = vec![
            vec![(0, [0.3, 0.0]), (1, [0.1, 0.0])],
            vec![(0, [0.4, 0.0]), (1, [0.05, 0.0])],
        ];
        let m = match_greedy(&ests, 1, &TH, &[true, true]);
        assert_eq!(m, vec![1, 0]);
    }

    #[test]
    fn strictly_below_threshold_and_valid_only() {
        let ests = vec![vec![(0, [0.5, 0.0])]];
        assert!(
            match_greedy(&ests, 1, &TH, &[true]).is_empty(),
            "0.5 is not < 0.5"
        );
        let ests = vec![vec![(0, [0.2, 0.0]), (1, [0.3, 0.0])]];
        assert_eq!(match_greedy(&ests, 1, &TH, &[false, true]), vec![1]);
        let ests = vec![vec![(0, [f64::INFINITY, 0.0])]];
        assert!(match_greedy(&ests, 1, &TH, &[true]).is_empty());
    }

    #[test]
    fn two_element_errors_need_both_below() {
        let th = [5.0, 50.0];
        let ok = vec![vec![(0, [4.0, 49.0])]];
        let bad_deg = vec![vec![(0, [5.0, 10.0])]];
        let bad_mm = vec![vec![(0, [1.0, 50.0])]];
        assert_eq!(match_greedy(&ok, 2, &th, &[true]), vec![0]);
        assert!(match_greedy(&bad_deg, 2, &th, &[true]).is_empty());
        assert!(match_greedy(&bad_mm, 2, &th, &[true]).is_empty());
        // The toolkit's rule: a later instance replaces the best only if
        // both elements are lower, so (1, 40) does not replace (2, 30).
        let ests = vec![vec![(0, [2.0, 30.0]), (1, [1.0, 40.0])]];
        assert_eq!(match_greedy(&ests, 2, &th, &[true, true]), vec![0]);
    }

    #[test]
    fn valid_instances_are_the_most_visible_per_target() {
        // Objects: 1, 2, 1, 1; visibility 0.2, 0.9, 0.8, 0.8; object 1 has
        // inst_count 2 → instances 2 and 3 (0.8, ties by order); object 2 is
        // not a target.
        let v = valid_instances(&[1, 2, 1, 1], &[0.2, 0.9, 0.8, 0.8], |o| {
            (o == 1).then_some(2)
        });
        assert_eq!(v, vec![false, false, true, true]);
    }
}
