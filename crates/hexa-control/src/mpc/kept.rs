//! Each stage's linearisation and ZOH, kept in a ring that turns with the plan (the
//! module docs of [`super`], "Kept linearisations").

use hexa_model::{DiscreteLinearisation, MatA, MatB, State, Thrusts, NU, NX};

/// A stage's linearisation as computed, kept for the steps after (module docs, "Kept
/// linearisations").
#[derive(Clone)]
pub(super) struct Kept<const ROTORS: usize = NU> {
    /// Whether the slot holds one.
    pub(super) valid: bool,
    /// The point it was computed at.
    pub(super) x: State,
    pub(super) t: Thrusts<ROTORS>,
    /// The body load its drift is for.
    pub(super) load: nalgebra::Vector6<f64>,
    pub(super) d: DiscreteLinearisation<ROTORS>,
    /// `Γ E`: how the drift moves with the load.
    pub(super) gamma_e: nalgebra::SMatrix<f64, NX, 6>,
}

/// The kept linearisations, one slot per stage, in a ring that turns with the plan.
pub(super) struct KeptStages<const ROTORS: usize = NU> {
    slots: Vec<Kept<ROTORS>>,
    /// The slot of stage 0.
    head: usize,
}

impl<const ROTORS: usize> KeptStages<ROTORS> {
    pub(super) fn new(n: usize) -> Self {
        let empty = Kept {
            valid: false,
            x: State::zeros(),
            t: Thrusts::<ROTORS>::zeros(),
            load: nalgebra::Vector6::zeros(),
            d: DiscreteLinearisation {
                Ad: MatA::identity(),
                Bd: MatB::zeros(),
                drift: State::zeros(),
            },
            gamma_e: nalgebra::SMatrix::zeros(),
        };
        Self {
            slots: vec![empty; n],
            head: 0,
        }
    }

    fn slot(&self, k: usize) -> usize {
        (self.head + k) % self.slots.len()
    }

    pub(super) fn stage(&self, k: usize) -> &Kept<ROTORS> {
        &self.slots[self.slot(k)]
    }

    pub(super) fn stage_mut(&mut self, k: usize) -> &mut Kept<ROTORS> {
        let i = self.slot(k);
        &mut self.slots[i]
    }

    /// Stage k + 1 becomes stage k; the new last stage has none.
    pub(super) fn shift(&mut self) {
        self.head = self.slot(1);
        let n = self.slots.len();
        self.stage_mut(n - 1).valid = false;
    }

    /// Forgets them all (the wind changed: the Jacobians depend on it).
    pub(super) fn forget(&mut self) {
        for s in &mut self.slots {
            s.valid = false;
        }
    }
}
