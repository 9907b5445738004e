//! The simulated world: the true plant (two flexible-joint arms, the object, the constraint
//! surface; RK4), what its sensors report of it, and the random numbers both draw from. Knows
//! nothing of buses, frames or controllers.

pub mod plant;
pub mod rng;
pub mod sensors;
