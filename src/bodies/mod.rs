//! Rigid bodies made of particles (thesis §2.3.2): [`body`] (state, construction from a
//! scene `<Object>`, explicit Euler), [`inertia`] (the primitives' tensors and a particle
//! cloud's), [`contact`] (impulses between bodies and against the walls).

pub mod body;
pub mod contact;
pub mod inertia;
