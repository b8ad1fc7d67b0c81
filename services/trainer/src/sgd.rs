//! Plain SGD with optional momentum, written out so its state (the momentum
//! buffers) can be checkpointed by name and restored.

use tch::Tensor;

pub struct Sgd {
    pub learning_rate: f64,
    pub momentum: f64,
    /// (name, parameter, momentum buffer)
    params: Vec<(String, Tensor, Option<Tensor>)>,
}

impl Sgd {
    pub fn new(params: Vec<(String, Tensor)>, learning_rate: f64, momentum: f64) -> Sgd {
        Sgd { learning_rate, momentum, params: params.into_iter().map(|(n, p)| (n, p, None)).collect() }
    }

    pub fn zero_grad(&mut self) {
        for (_, p, _) in &mut self.params {
            let mut g = p.grad();
            if g.defined() {
                let _ = g.zero_();
            }
        }
    }

    /// p ← p − lr · (g or the momentum buffer μ·b + g).
    pub fn step(&mut self) {
        let (lr, mu) = (self.learning_rate, self.momentum);
        tch::no_grad(|| {
            for (_, p, buf) in &mut self.params {
                let g = p.grad();
                if !g.defined() {
                    continue;
                }
                let d = if mu > 0.0 {
                    let b = match buf.take() {
                        Some(b) => b * mu + &g,
                        None => g.copy(),
                    };
                    *buf = Some(b.shallow_clone());
                    b
                } else {
                    g
                };
                let _ = p.f_sub_(&(d * lr)).expect("parameter update");
            }
        });
    }

    /// Copies of the parameters (MIR's virtual step restores them afterwards).
    pub fn save_parameters(&self) -> Vec<Tensor> {
        tch::no_grad(|| self.params.iter().map(|(_, p, _)| p.detach().copy()).collect())
    }

    pub fn restore_parameters(&mut self, saved: &[Tensor]) {
        tch::no_grad(|| {
            for ((_, p, _), s) in self.params.iter_mut().zip(saved) {
                p.copy_(s);
            }
        });
    }

    /// A step without touching the momentum buffers (MIR's virtual update).
    pub fn virtual_step(&mut self) {
        let lr = self.learning_rate;
        tch::no_grad(|| {
            for (_, p, _) in &mut self.params {
                let g = p.grad();
                if g.defined() {
                    let _ = p.f_sub_(&(g * lr)).expect("parameter update");
                }
            }
        });
    }

    /// Momentum buffers by parameter name.
    pub fn state(&self) -> Vec<(String, Tensor)> {
        self.params.iter().filter_map(|(n, _, b)| b.as_ref().map(|b| (n.clone(), b.shallow_clone()))).collect()
    }

    pub fn restore_state(&mut self, buffers: &[(String, Tensor)]) {
        for (n, _, b) in &mut self.params {
            if let Some((_, t)) = buffers.iter().find(|(bn, _)| bn == n) {
                *b = Some(t.shallow_clone());
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::{Kind, Reduction};

    #[test]
    fn one_step_is_p_minus_lr_times_the_gradient() {
        let p = Tensor::from_slice(&[1.0f32, -2.0]).set_requires_grad(true);
        let mut sgd = Sgd::new(vec![("p".into(), p.shallow_clone())], 0.1, 0.0);
        // loss = Σ p², gradient 2p.
        (&p * &p).sum(Kind::Float).backward();
        sgd.step();
        assert_eq!(Vec::<f32>::try_from(p.detach()).unwrap(), [0.8, -1.6]);
        sgd.zero_grad();
        let saved = sgd.save_parameters();
        p.mse_loss(&Tensor::zeros([2], (Kind::Float, tch::Device::Cpu)), Reduction::Sum).backward();
        sgd.virtual_step();
        sgd.restore_parameters(&saved);
        assert_eq!(Vec::<f32>::try_from(p.detach()).unwrap(), [0.8, -1.6]);
    }
}
