//! Navigation: turns a plan into position setpoints. For now the bring-up scenarios
//! ([`scenario`]); the mission modes join here.

pub mod mission;
pub mod scenario;
pub mod trajectory;
