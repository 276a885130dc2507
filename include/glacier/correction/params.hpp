// The density correction's parameters and statistics (docs/model.md §1.7):
// the methods, the error norm the tolerance applies to, and each variant's
// switch. The methods themselves: position_based.hpp, gradient_shift.hpp,
// linearized.hpp; the iteration that runs them: corrector.hpp.
#pragma once

#include "glacier/core/types.hpp"

namespace glacier {

enum class CorrectionMethod { PositionBased, GradientShift };
/// Weight of the gradient shift: the kernel gradient (a descent direction of
/// the density error, the default) or the paper's literal sqrt(r) weight.
enum class ShiftWeight { Kernel, Paper };
enum class ErrorNorm { Max, Mean };
/// Where the position-based lambda's denominator sum_k |grad_k C_i|^2 + eps_r
/// is taken: at every evaluation (Newton-Jacobi on the constraint, the
/// default), or once, at the step's first evaluation, and kept for the step's
/// later ones, which then sum only the density. Kept, each iteration is a
/// Jacobi step on a diagonal fixed at the provisional positions, as implicit
/// incompressible SPH fixes its diagonal for a step.
enum class Denominator { Each, First };
/// How a linearized round updates its displacement: a Jacobi step (scaled
/// by omega, optionally Chebyshev-accelerated), or an Orthomin(1) step
/// (Vinsome 1976): the Jacobi direction made conjugate to the last step's
/// (in the density change it causes) and taken to the length that minimises
/// the predicted compression's sum of squares.
enum class LinearUpdate { Jacobi, Orthomin };
/// The lambda a boundary particle carries into the displacement
/// (docs/model.md §1.8): the Shepard average of the fluid's around it, seen
/// only by compressed fluid (lambda_i != 0); or the fluid's lambda fitted
/// linearly around it and evaluated at its centre, seen by every fluid
/// particle, free surface included.
enum class WallLambda { Shepard, Linear };

struct CorrectionParams {
  CorrectionMethod method = CorrectionMethod::PositionBased;
  real tolerance = 1e-3;            ///< stop when the error norm is below this
  ErrorNorm norm = ErrorNorm::Max;  ///< which error the tolerance applies to
  /// ... and, where positive, the max error below this too: with the mean
  /// norm, a bound on the worst particle that the mean does not see.
  real max_tolerance = 0;
  int min_iterations = 0;
  int max_iterations = 100;
  bool clamp = true;       ///< correct compression only
  real relaxation = 1e-3;  ///< eps_r h^2 of the position-based method (dimensionless)
  real omega = 0.6;        ///< under-relaxation of the position-based Jacobi update
  real shift_step = 1.0;   ///< alpha of the gradient shift (dimensionless)
  ShiftWeight shift_weight = ShiftWeight::Kernel;
  /// Chebyshev semi-iterative acceleration of the Jacobi update (Wang 2015,
  /// "A Chebyshev semi-iterative approach for accelerating projective and
  /// position-based dynamics"): the estimated spectral radius rho of the
  /// iteration, 0 for plain Jacobi. Each update becomes
  /// x_{k+1} = w_{k+1} (x_jacobi - x_{k-1}) + x_{k-1}, w from rho.
  real chebyshev_rho = 0;
  int chebyshev_delay = 2;                      ///< plain iterations before the acceleration starts
  Denominator denominator = Denominator::Each;  ///< position-based method only
  /// Position-based method over a split list only: each round fixes the
  /// kernel gradients at its start and iterates on the density predicted to
  /// first order from the displacement (DensityCorrector::apply_linearized);
  /// the rounds repeat until the density measured at the moved positions
  /// meets the tolerance. The denominator is each round's, whatever
  /// `denominator` says.
  bool linearize = false;
  /// Linearized: a round's iteration stops when the predicted error is below
  /// this fraction of the tolerance (the true density, measured next round,
  /// lies above the first-order prediction).
  real linear_target = 0.7;
  /// Linearized: ... and below this fraction of the error the round starts
  /// from, whichever is larger.
  real linear_forcing = 0.2;
  /// Linearized: rounds of updates made at least once the first is needed. A
  /// second one re-linearizes where the first-order model was poorest (the
  /// particles that moved most), which the mean error alone does not ask for.
  int linear_rounds = 1;
  /// Linearized: the update of a round's displacement.
  LinearUpdate linear_update = LinearUpdate::Jacobi;
  WallLambda wall_lambda = WallLambda::Shepard;
};

struct CorrectionStats {
  int iterations = 0;   ///< position updates made (linearized: updates of the displacement)
  int rounds = 0;       ///< linearized: rounds begun (kernel gradients fixed anew), else 0
  int fallbacks = 0;    ///< linearized Orthomin: rounds finished with Jacobi updates
  real max_error = 0;   ///< max over fluid of |rho/rho0 - 1| (compression only when clamped)
  real mean_error = 0;  ///< mean of the same
  bool converged = false;
};

}  // namespace glacier
