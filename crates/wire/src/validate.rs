//! Small checks shared by the messages' `validate` methods.

use crate::error::WireError;

pub(crate) fn finite(field: &'static str, v: f32) -> Result<(), WireError> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(WireError::invalid(field, format!("{v} is not finite")))
    }
}

pub(crate) fn non_negative(field: &'static str, v: f32) -> Result<(), WireError> {
    finite(field, v)?;
    if v >= 0.0 {
        Ok(())
    } else {
        Err(WireError::invalid(field, format!("{v} is negative")))
    }
}

pub(crate) fn positive(field: &'static str, v: f32) -> Result<(), WireError> {
    finite(field, v)?;
    if v > 0.0 {
        Ok(())
    } else {
        Err(WireError::invalid(field, format!("{v} is not positive")))
    }
}

pub(crate) fn in_range(field: &'static str, v: f32, lo: f32, hi: f32) -> Result<(), WireError> {
    finite(field, v)?;
    if (lo..=hi).contains(&v) {
        Ok(())
    } else {
        Err(WireError::invalid(
            field,
            format!("{v} is outside {lo}..={hi}"),
        ))
    }
}

pub(crate) fn max_len(field: &'static str, len: usize, max: usize) -> Result<(), WireError> {
    if len <= max {
        Ok(())
    } else {
        Err(WireError::invalid(
            field,
            format!("{len} entries, at most {max} allowed"),
        ))
    }
}

/// A symmetric 2x2 or 3x3 covariance given by its upper triangle: diagonal finite and
/// non-negative, every off-diagonal within Cauchy-Schwarz (|c_ij| <= sqrt(c_ii c_jj)).
/// `upper` is row-major upper triangle: 2x2 = [xx, xy, yy]; 3x3 = [xx, xy, xt, yy, yt, tt].
pub(crate) fn covariance(field: &'static str, upper: &[f32]) -> Result<(), WireError> {
    let n = match upper.len() {
        3 => 2,
        6 => 3,
        _ => return Err(WireError::invalid(field, "not an upper triangle")),
    };
    let at = |i: usize, j: usize| {
        let (i, j) = if i <= j { (i, j) } else { (j, i) };
        // Index of (i, j), i <= j, in the row-major upper triangle.
        upper[i * n - i * (i + 1) / 2 + j]
    };
    for v in upper {
        finite(field, *v)?;
    }
    for i in 0..n {
        if at(i, i) < 0.0 {
            return Err(WireError::invalid(
                field,
                format!("variance {i} is negative"),
            ));
        }
    }
    for i in 0..n {
        for j in i + 1..n {
            let bound = (f64::from(at(i, i)) * f64::from(at(j, j))).sqrt();
            // Relative slack for f32 rounding of a correlation of exactly +-1.
            if f64::from(at(i, j)).abs() > bound * (1.0 + 1e-5) + 1e-30 {
                return Err(WireError::invalid(
                    field,
                    format!("covariance ({i},{j}) exceeds sqrt of the variances"),
                ));
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn covariance_checks() {
        assert!(covariance("c", &[1.0, 0.5, 1.0]).is_ok());
        assert!(covariance("c", &[1.0, 1.5, 1.0]).is_err());
        assert!(covariance("c", &[-1.0, 0.0, 1.0]).is_err());
        assert!(covariance("c", &[1.0, 0.0, 0.0, 4.0, 1.9, 1.0]).is_ok());
        assert!(covariance("c", &[1.0, 0.0, 0.0, 4.0, 2.1, 1.0]).is_err());
        assert!(covariance("c", &[1.0, 0.0, f32::NAN, 4.0, 0.0, 1.0]).is_err());
        assert!(covariance("c", &[0.0, 0.0, 0.0]).is_ok());
    }
}
