//! Scenarios: TOML scenario files and scenarios built from a MovingAI `.map` + `.scen` pair.

pub mod run;
