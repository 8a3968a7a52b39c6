//! The loss functions of the six training terms (DESIGN §5), on class-major
//! tensors: logits `[classes, n]`, one column per pixel, point or cluster.
//! Targets arrive as dense weighted one-hot matrices built on the CPU, so no
//! loss needs a gather (whose backward is serial on the CPU backends).

use burn::tensor::{activation, Device, Tensor, TensorData};

/// A one-hot target `[classes, n]`: column `j` holds 1 at row `targets[j]`;
/// `None` columns are all zero (ignored).
pub fn one_hot(classes: usize, targets: &[Option<usize>], device: &Device) -> Tensor<2> {
    weighted_one_hot(&vec![1.0; classes], targets, device)
}

/// A one-hot target whose column `j` holds `class_weight[targets[j]]`:
/// [`cross_entropy`] then averages with those weights (class balancing).
pub fn weighted_one_hot(class_weight: &[f32], targets: &[Option<usize>], device: &Device) -> Tensor<2> {
    let (classes, n) = (class_weight.len(), targets.len());
    let mut data = vec![0f32; classes * n];
    for (j, t) in targets.iter().enumerate() {
        if let Some(c) = *t {
            data[c * n + j] = class_weight[c];
        }
    }
    Tensor::from_data(TensorData::new(data, [classes, n]), device)
}

/// Mean cross-entropy over the columns `target` marks (a one-hot from
/// [`one_hot`], or weighted from [`weighted_one_hot`]: the weighted mean);
/// zero when it marks none.
pub fn cross_entropy(logits: Tensor<2>, target: Tensor<2>) -> Tensor<1> {
    let marked = target.clone().sum().clamp_min(1.0);
    let log_p = activation::log_softmax(logits, 0);
    (log_p * target).sum().neg() / marked
}

/// Jensen-Shannon divergence between the class distributions of two logit
/// matrices, column by column (nats, in [0, ln 2]), averaged with `weight` (`[n]`).
pub fn js_divergence(p_logits: Tensor<2>, q_logits: Tensor<2>, weight: Tensor<1>) -> Tensor<1> {
    let (log_p, log_q) = (
        activation::log_softmax(p_logits, 0),
        activation::log_softmax(q_logits, 0),
    );
    let (p, q) = (log_p.clone().exp(), log_q.clone().exp());
    let log_m = ((p.clone() + q.clone()) * 0.5).clamp_min(1e-12).log();
    let per_column = ((p * (log_p - log_m.clone())) + (q * (log_q - log_m)))
        .sum_dim(0)
        .reshape([-1])
        * 0.5;
    let total = weight.clone().sum().clamp_min(1e-6);
    (per_column * weight).sum() / total
}

/// Binary cross-entropy of logits against 0/1 targets, averaged over all
/// entries, in the overflow-free form max(x, 0) − x·t + ln(1 + e^−|x|).
pub fn binary_cross_entropy(logits: Tensor<2>, target: Tensor<2>) -> Tensor<1> {
    let softplus = logits.clone().abs().neg().exp().log1p();
    (logits.clone().clamp_min(0.0) - logits * target + softplus).mean()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn device() -> Device {
        Device::flex()
    }

    fn matrix(rows: &[&[f32]]) -> Tensor<2> {
        let (r, c) = (rows.len(), rows[0].len());
        let data: Vec<f32> = rows.iter().flat_map(|row| row.iter().copied()).collect();
        Tensor::from_data(TensorData::new(data, [r, c]), &device())
    }

    fn scalar(t: Tensor<1>) -> f64 {
        t.into_scalar::<f32>() as f64
    }

    #[test]
    fn cross_entropy_counts_only_marked_columns() {
        // Column 0: logits (ln 1, ln 3) → p = (0.25, 0.75), target class 1 → −ln 0.75.
        // Column 1: target class 0 with p = 0.5 → ln 2. Column 2: unmarked.
        let logits = matrix(&[&[0.0, 0.0, 9.0], &[3f32.ln(), 0.0, -9.0]]);
        let target = one_hot(2, &[Some(1), Some(0), None], &device());
        let expected = (-(0.75f64.ln()) + 2f64.ln()) / 2.0;
        assert!((scalar(cross_entropy(logits, target)) - expected).abs() < 1e-6);
        // Weighted: class 1 counts 3 times as much as class 0.
        let logits = matrix(&[&[0.0, 0.0, 9.0], &[3f32.ln(), 0.0, -9.0]]);
        let weighted = weighted_one_hot(&[1.0, 3.0], &[Some(1), Some(0), None], &device());
        let expected = (3.0 * -(0.75f64.ln()) + 2f64.ln()) / 4.0;
        assert!((scalar(cross_entropy(logits, weighted)) - expected).abs() < 1e-6);
        let nothing = one_hot(2, &[None, None, None], &device());
        assert_eq!(
            scalar(cross_entropy(matrix(&[&[1.0, 2.0, 3.0], &[0.0, 0.0, 0.0]]), nothing)),
            0.0
        );
    }

    #[test]
    fn js_of_known_distributions() {
        // p = (1, 0) vs q = (0, 1) (as near as logits get): JS = ln 2. p = q: 0.
        // p = (0.5, 0.5) vs q = (1, 0): m = (0.75, 0.25),
        // JS = ½[0.5 ln(0.5/0.75) + 0.5 ln(0.5/0.25)] + ½[1 ln(1/0.75)].
        let p = matrix(&[&[30.0, 0.0, 0.0], &[-30.0, 0.0, 0.0]]);
        let q = matrix(&[&[-30.0, 0.0, 30.0], &[30.0, 0.0, -30.0]]);
        let third = 0.5 * (0.5 * (0.5f64 / 0.75).ln() + 0.5 * 2f64.ln()) + 0.5 * (1.0f64 / 0.75).ln();
        let each = |w: [f32; 3]| {
            let weight = Tensor::from_data(TensorData::new(w.to_vec(), [3]), &device());
            scalar(js_divergence(p.clone(), q.clone(), weight))
        };
        assert!((each([1.0, 0.0, 0.0]) - 2f64.ln()).abs() < 1e-5);
        assert!(each([0.0, 1.0, 0.0]).abs() < 1e-7);
        assert!((each([0.0, 0.0, 1.0]) - third).abs() < 1e-5);
        assert!((each([1.0, 1.0, 1.0]) - (2f64.ln() + third) / 3.0).abs() < 1e-5);
    }

    #[test]
    fn binary_cross_entropy_of_presence() {
        // Logit 0 against 1: ln 2; logit ln 3 (p = 0.75) against 0: −ln 0.25; logit −40 against 0: ~0.
        let logits = matrix(&[&[0.0, 3f32.ln(), -40.0]]);
        let target = matrix(&[&[1.0, 0.0, 0.0]]);
        let expected = (2f64.ln() - 0.25f64.ln()) / 3.0;
        assert!((scalar(binary_cross_entropy(logits, target)) - expected).abs() < 1e-6);
    }
}
