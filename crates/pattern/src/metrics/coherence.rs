//! Magnitude-squared coherence, exactly as `scipy.signal.coherence` computes it with its
//! defaults: Welch averaging, periodic Hann window of `nperseg` samples, 50 % overlap
//! (`noverlap = nperseg // 2`), `nfft = nperseg`, each segment detrended by its mean
//! (`detrend='constant'`), one-sided spectrum. When the signal is shorter than `nperseg`,
//! scipy shrinks `nperseg` to the signal length, and so does this.
//!
//! C(f) = |Pxy(f)|² / (Pxx(f) Pyy(f)); the density scaling, the one-sided doubling and the
//! segment mean all cancel in the ratio, so only the summed cross and auto spectra are formed.

use realfft::RealFftPlanner;
use serde::{Deserialize, Serialize};

/// Coherence of two signals sampled at a uniform arc-length step.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Coherence {
    /// Spatial frequencies, cycles per metre.
    pub frequency_per_m: Vec<f64>,
    /// C(f) in [0, 1]; 0 where a spectrum vanishes (scipy would give NaN there).
    pub value: Vec<f64>,
}

/// scipy's `get_window('hann', n)` (periodic, `sym=False`).
fn hann_periodic(n: usize) -> Vec<f64> {
    if n == 1 {
        return vec![1.0];
    }
    (0..n)
        .map(|k| 0.5 - 0.5 * (std::f64::consts::TAU * k as f64 / n as f64).cos())
        .collect()
}

/// Coherence of `x` and `y` (same length; the longer is cut to the shorter) sampled at
/// `fs` samples per metre, segments of `nperseg` samples. Empty for fewer than 2 samples.
pub fn coherence(x: &[f64], y: &[f64], fs: f64, nperseg: usize) -> Coherence {
    let n = x.len().min(y.len());
    if n < 2 || nperseg < 2 {
        return Coherence::default();
    }
    let nperseg = nperseg.min(n);
    let noverlap = nperseg / 2;
    let step = nperseg - noverlap;
    let segments = (n - nperseg) / step + 1;
    let window = hann_periodic(nperseg);
    let mut planner = RealFftPlanner::<f64>::new();
    let fft = planner.plan_fft_forward(nperseg);
    let bins = nperseg / 2 + 1;
    let mut sxx = vec![0.0; bins];
    let mut syy = vec![0.0; bins];
    let mut sxy = vec![(0.0, 0.0); bins];
    let mut bx = fft.make_input_vec();
    let mut by = fft.make_input_vec();
    let mut fx = fft.make_output_vec();
    let mut fy = fft.make_output_vec();
    let mut scratch = fft.make_scratch_vec();
    for s in 0..segments {
        let start = s * step;
        let xs = &x[start..start + nperseg];
        let ys = &y[start..start + nperseg];
        let mx = xs.iter().sum::<f64>() / nperseg as f64;
        let my = ys.iter().sum::<f64>() / nperseg as f64;
        for k in 0..nperseg {
            bx[k] = (xs[k] - mx) * window[k];
            by[k] = (ys[k] - my) * window[k];
        }
        fft.process_with_scratch(&mut bx, &mut fx, &mut scratch)
            .expect("buffer sizes come from the plan");
        fft.process_with_scratch(&mut by, &mut fy, &mut scratch)
            .expect("buffer sizes come from the plan");
        for k in 0..bins {
            sxx[k] += fx[k].norm_sqr();
            syy[k] += fy[k].norm_sqr();
            // scipy's csd forms conj(X) * Y
            let c = fx[k].conj() * fy[k];
            sxy[k].0 += c.re;
            sxy[k].1 += c.im;
        }
    }
    let value = (0..bins)
        .map(|k| {
            let den = sxx[k] * syy[k];
            if den > 0.0 {
                (sxy[k].0 * sxy[k].0 + sxy[k].1 * sxy[k].1) / den
            } else {
                0.0
            }
        })
        .collect();
    let frequency_per_m = (0..bins).map(|k| k as f64 * fs / nperseg as f64).collect();
    Coherence {
        frequency_per_m,
        value,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn identical_signals_are_fully_coherent() {
        let x: Vec<f64> = (0..1000)
            .map(|k| (k as f64 * 0.37).sin() + 0.1 * (k as f64 * 1.3).cos())
            .collect();
        let c = coherence(&x, &x, 100.0, 256);
        assert_eq!(c.value.len(), 129);
        assert!(c.value.iter().all(|v| (v - 1.0).abs() < 1e-9));
        assert!((c.frequency_per_m[128] - 50.0).abs() < 1e-12);
    }
}
