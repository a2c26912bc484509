//! Weight normalisation, effective sample size and systematic resampling.

use rand::Rng;

/// Normalised weights from log-weights (max-shifted, so no under/overflow).
#[must_use]
pub fn normalized_weights(log_weights: &[f64]) -> Vec<f64> {
    let max = log_weights
        .iter()
        .copied()
        .fold(f64::NEG_INFINITY, f64::max);
    if !max.is_finite() {
        let n = log_weights.len().max(1) as f64;
        return vec![1.0 / n; log_weights.len()];
    }
    let mut w: Vec<f64> = log_weights.iter().map(|lw| (lw - max).exp()).collect();
    let sum: f64 = w.iter().sum();
    for x in &mut w {
        *x /= sum;
    }
    w
}

/// N_eff = 1 / Σ wᵢ² for normalised weights.
#[must_use]
pub fn effective_sample_size(weights: &[f64]) -> f64 {
    let sum_sq: f64 = weights.iter().map(|w| w * w).sum();
    if sum_sq > 0.0 { 1.0 / sum_sq } else { 0.0 }
}

/// Systematic (low-variance) resampling: one uniform draw, N evenly spaced pointers.
/// Returns the index of the parent of each new particle, in ascending order.
pub fn systematic<R: Rng>(weights: &[f64], rng: &mut R) -> Vec<usize> {
    let n = weights.len();
    if n == 0 {
        return Vec::new();
    }
    let step = 1.0 / n as f64;
    let mut pointer = rng.random::<f64>() * step;
    let mut parents = Vec::with_capacity(n);
    let mut cumulative = weights[0];
    let mut i = 0;
    for _ in 0..n {
        while pointer > cumulative && i + 1 < n {
            i += 1;
            cumulative += weights[i];
        }
        parents.push(i);
        pointer += step;
    }
    parents
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn systematic_resampling_follows_the_weights() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let parents = systematic(&[0.5, 0.0, 0.25, 0.25], &mut rng);
        assert_eq!(parents.len(), 4);
        assert_eq!(parents.iter().filter(|&&p| p == 0).count(), 2);
        assert!(!parents.contains(&1));
        assert_eq!(parents.iter().filter(|&&p| p == 2).count(), 1);
        assert_eq!(parents.iter().filter(|&&p| p == 3).count(), 1);
    }

    #[test]
    fn weights_and_neff() {
        let w = normalized_weights(&[-1000.0, -1000.0]);
        assert!((w[0] - 0.5).abs() < 1e-12);
        assert!((effective_sample_size(&w) - 2.0).abs() < 1e-12);
        let w = normalized_weights(&[0.0, -1e9, -1e9]);
        assert!((effective_sample_size(&w) - 1.0).abs() < 1e-12);
    }
}
