//! softsub: a simulator of soft and viscous substances (dough, mud, jelly, honey) after
//! Bonnet (2010), with a data-parallel GPU compute solver and a CPU reference path.

pub mod output;
pub mod scene;
