//! Penalty and objective weight sets: `qfleet` (derived hard weight, sum of costs) and `paper`.
//!
//! Hard constraints (one-hot, adjacency, vertex, swap) are zero exactly on valid joint plans. In
//! the `qfleet` set their weight is derived per QUBO from the soft terms (see
//! [`crate::mapf::encode`]), so breaking a hard constraint never lowers the energy. The `paper`
//! set reproduces the seed paper's hand-tuned weights and soft terms for comparison.

/// How the hard-constraint weights are chosen.
#[derive(Copy, Clone, Debug, PartialEq, serde::Serialize)]
pub enum HardWeights {
    /// `P = factor * (margin + (soft energy of a known valid plan, or the largest any valid plan
    /// can have) - (lowest soft energy any state can reach))`; one-hot gets `2P`, adjacency,
    /// vertex and swap `P`.
    Derived { margin: f64, factor: f64 },
    /// Fixed weights: one-hot, adjacency, collisions (vertex and swap).
    Fixed { hot: f64, adj: f64, crash: f64 },
}

/// All weights of one window encoding.
#[derive(Copy, Clone, Debug, PartialEq, serde::Serialize)]
pub struct Penalties {
    pub hard: HardWeights,
    /// Encode swap conflicts exactly (auxiliary product variables); the paper does not.
    pub swap: bool,
    /// Cost of each step a robot is not at its goal (sum of costs).
    pub step_cost: f64,
    /// Weight of the exact BFS cost-to-go at the window's last step.
    pub cost_to_go: f64,
    /// The paper's start condition. The start is fixed structurally (step 0 is not a variable,
    /// as in the paper's own pre-processing), so this weight is recorded but has no effect.
    pub k_start: f64,
    /// Late-time goal reward: `-k_goal * (1 + t / W)` for being at the goal at step `t`.
    pub k_goal: f64,
    /// Goal lock: `k_lock * x[g,t] * (1 - x[g,t+1])`.
    pub k_lock: f64,
    /// Backtracking: `k_bt` for every pair of steps at the same non-goal cell.
    pub k_bt: f64,
    /// Softening of backtracking onto cells visited in earlier windows (fraction of `k_bt`).
    pub bt_history_factor: f64,
    /// Teleportation: `k_tp` for being at the goal before its Manhattan distance allows.
    pub k_tp: f64,
    /// Approximation penalty when the goal is out of the window's reach: `k_goal_approx *
    /// (t / W) * (manhattan(c, goal) + potential * blocked neighbours of c)`.
    pub k_goal_approx: f64,
    /// Obstacle potential field weight inside the approximation penalty.
    pub potential: f64,
    /// Normalisation: scale every coefficient so the largest magnitude equals this.
    pub scale: Option<f64>,
}

impl Penalties {
    /// qfleet's default: sum of costs plus exact cost-to-go, derived hard weight, exact swaps.
    pub fn qfleet() -> Self {
        Penalties {
            hard: HardWeights::Derived { margin: 1.0, factor: 1.0 },
            swap: true,
            step_cost: 1.0,
            cost_to_go: 1.0,
            k_start: 0.0,
            k_goal: 0.0,
            k_lock: 0.0,
            k_bt: 0.0,
            bt_history_factor: 0.0,
            k_tp: 0.0,
            k_goal_approx: 0.0,
            potential: 0.0,
            scale: None,
        }
    }

    /// The paper's weight set (K_hot 9, K_adj 4.8, K_start 6.5, K_goal 3, K_lock 4, K_bt 2.3,
    /// K_tp 1.2, K_goal_approx 0.7, K_crash 3), its soft terms, no swap constraint.
    pub fn paper() -> Self {
        Penalties {
            hard: HardWeights::Fixed { hot: 9.0, adj: 4.8, crash: 3.0 },
            swap: false,
            step_cost: 0.0,
            cost_to_go: 0.0,
            k_start: 6.5,
            k_goal: 3.0,
            k_lock: 4.0,
            k_bt: 2.3,
            bt_history_factor: 0.5,
            k_tp: 1.2,
            k_goal_approx: 0.7,
            potential: 0.25,
            scale: Some(1.0),
        }
    }

    /// The same set with hard weights multiplied by `factor` (used by re-solve attempts).
    pub fn strengthened(mut self, factor: f64) -> Self {
        self.hard = match self.hard {
            HardWeights::Derived { margin, factor: f } => HardWeights::Derived { margin, factor: f * factor },
            HardWeights::Fixed { hot, adj, crash } => {
                HardWeights::Fixed { hot: hot * factor, adj: adj * factor, crash: crash * factor }
            }
        };
        self
    }
}

impl Default for Penalties {
    fn default() -> Self {
        Self::qfleet()
    }
}
