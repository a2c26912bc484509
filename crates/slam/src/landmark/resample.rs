//! Weight normalisation, effective sample size and systematic resampling.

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

// Effective sample size and systematic resampling are the same for every particle filter
// in the crate: one implementation, in the laser filter's module.
pub use crate::particle_filter::{effective_sample_size, systematic_resample as systematic};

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
