// bdf: CVODE's variable-order, variable-step BDF (SUNDIALS), for stiff diagrams. One CVode call
// in CV_ONE_STEP mode per accepted step, stopped at the run's next hit (CVodeSetStopTime), Newton
// iteration with a dense direct linear solver, and the Jacobian by CVODE's finite differences of
// the plan's stages (every evaluation is one stage of the diagram, at a time and state of
// CVODE's choosing: the plan finds out where it is). The per-state tolerances are those of rk45
// (error_weight: the states' StateScale), through CVODE's error-weight function. Dense output is
// CVODE's own interpolating polynomial (CVodeGetDky); after a discrete change of the diagram (a hit
// that is not a mere sample) CVODE restarts at order 1 from the state there (CVodeReInit).
#include <cmath>
#include <exception>
#include <string>

#include <cvode/cvode.h>
#include <nvector/nvector_serial.h>
#include <sundials/sundials_context.h>
#include <sunlinsol/sunlinsol_dense.h>
#include <sunmatrix/sunmatrix_dense.h>

#include "blockflow/error.hpp"
#include "blockflow/params.hpp"
#include "variable_step.hpp"

namespace blockflow {
namespace {

class CvodeBdf final : public VariableStepSolver {
 public:
  CvodeBdf(std::size_t n, const Options& o) : n_(n), o_(o) {
    if (o_.weights.size() != n) o_.weights.assign(n, 1.0);
    if (o_.floors.size() != n) o_.floors.assign(n, 0.0);
    check(SUNContext_Create(nullptr, &ctx_), "SUNContext_Create");
    const auto len = static_cast<sunindextype>(n);
    y_ = N_VNew_Serial(len, ctx_);
    dense_ = N_VNew_Serial(len, ctx_);
    ele_ = N_VNew_Serial(len, ctx_);
    ewt_ = N_VNew_Serial(len, ctx_);
    if (!y_ || !dense_ || !ele_ || !ewt_) throw Error("bdf: out of memory");
    A_ = SUNDenseMatrix(len, len, ctx_);
    ls_ = SUNLinSol_Dense(y_, A_, ctx_);
    if (!A_ || !ls_) throw Error("bdf: out of memory");
  }
  ~CvodeBdf() override {
    CVodeFree(&mem_);
    SUNLinSolFree(ls_);
    SUNMatDestroy(A_);
    for (N_Vector v : {y_, dense_, ele_, ewt_})
      N_VDestroy(v);
    SUNContext_Free(&ctx_);
  }

  void start(StageSystem& f, State& x, double t0) override {
    f_ = &f;
    std::copy(x.begin(), x.end(), N_VGetArrayPointer(y_));
    // A new CVODE for each run, so that nothing of the last one (its Jacobian, the linear
    // solver's counts, which CVodeReInit keeps) makes this run differ from it.
    CVodeFree(&mem_);
    mem_ = CVodeCreate(CV_BDF, ctx_);
    if (!mem_) throw Error("bdf: out of memory");
    check(CVodeInit(mem_, &rhs, t0, y_), "CVodeInit");
    check(CVodeSetLinearSolver(mem_, ls_, A_), "CVodeSetLinearSolver");
    check(CVodeSetUserData(mem_, this), "CVodeSetUserData");
    check(CVodeSetErrHandlerFn(mem_, &on_error, this), "CVodeSetErrHandlerFn");
    check(CVodeWFtolerances(mem_, &weights), "CVodeWFtolerances");
    if (std::isfinite(o_.max_step)) check(CVodeSetMaxStep(mem_, o_.max_step), "CVodeSetMaxStep");
    check(CVodeSetMaxNumSteps(mem_, 100000), "CVodeSetMaxNumSteps");
    if (o_.first_step > 0) check(CVodeSetInitStep(mem_, o_.first_step), "CVodeSetInitStep");
    worst_norm_ = 0;
    worst_state_ = 0;
    base_ = {};
  }

  double step(StageSystem& f, State& x, double t, double t_limit, bool) override {
    f_ = &f;
    if (restart_) {  // a discrete change at t: BDF's history is of the system before it
      std::copy(x.begin(), x.end(), N_VGetArrayPointer(y_));
      add_counts(base_);
      check(CVodeReInit(mem_, t, y_), "CVodeReInit");
      restart_ = false;
    }
    check(CVodeSetStopTime(mem_, t_limit), "CVodeSetStopTime");
    double t_new = t;
    message_.clear();
    const int flag = CVode(mem_, t_limit, y_, &t_new, CV_ONE_STEP);
    if (failure_) {  // a block threw inside a stage: its error, as thrown
      std::exception_ptr e = failure_;
      failure_ = nullptr;
      std::rethrow_exception(e);
    }
    if (flag < 0) {
      CVodeGetEstLocalErrors(mem_, ele_);
      CVodeGetErrWeights(mem_, ewt_);
      double tcur = t;
      CVodeGetCurrentTime(mem_, &tcur);
      throw StepFailure{
          tcur, worst(),
          message_.empty() ? "CVODE failed (flag " + std::to_string(flag) + ")" : message_};
    }
    if (flag == CV_TSTOP_RETURN) t_new = t_limit;  // exactly: the hit's own time
    std::copy(N_VGetArrayPointer(y_), N_VGetArrayPointer(y_) + n_, x.begin());
    // The achieved tolerance of this step: the weighted norm of its local error estimate.
    CVodeGetEstLocalErrors(mem_, ele_);
    CVodeGetErrWeights(mem_, ewt_);
    double sum = 0;
    for (std::size_t i = 0; i < n_; ++i) {
      const double q = N_VGetArrayPointer(ele_)[i] * N_VGetArrayPointer(ewt_)[i];
      sum += q * q;
    }
    const double norm = n_ ? std::sqrt(sum / static_cast<double>(n_)) : 0;
    if (norm > worst_norm_) worst_norm_ = norm, worst_state_ = worst();
    return t_new;
  }

  void discontinuity() override { restart_ = true; }

  void dense(double t, double* x) const override {
    CVodeGetDky(mem_, t, 0, dense_);
    std::copy(N_VGetArrayPointer(dense_), N_VGetArrayPointer(dense_) + n_, x);
  }

  void report(SolverReport& r) const override {
    Counts c = base_;
    add_counts(c);
    r.steps = c.steps;
    r.rejected = c.rejected;
    r.evaluations = c.evaluations;
    r.jacobians = c.jacobians;
    r.error_estimate = worst_norm_;
  }
  std::size_t worst_state() const override { return worst_state_; }

 private:
  struct Counts {
    std::int64_t steps = 0, rejected = 0, evaluations = 0, jacobians = 0;
  };
  /// Adds what CVODE counted since its last (re)initialisation to `c`.
  void add_counts(Counts& c) const {
    long steps = 0, fails = 0, conv = 0, rhs = 0, lin_rhs = 0, jac = 0;
    CVodeGetNumSteps(mem_, &steps);
    CVodeGetNumErrTestFails(mem_, &fails);
    CVodeGetNumNonlinSolvConvFails(mem_, &conv);
    CVodeGetNumRhsEvals(mem_, &rhs);
    CVodeGetNumLinRhsEvals(mem_, &lin_rhs);
    CVodeGetNumJacEvals(mem_, &jac);
    c.steps += steps;
    c.rejected += fails + conv;
    c.evaluations += rhs + lin_rhs;
    c.jacobians += jac;
  }
  /// The state of the largest weighted local error.
  std::size_t worst() const {
    std::size_t w = 0;
    double largest = -1;
    for (std::size_t i = 0; i < n_; ++i) {
      const double q = std::abs(N_VGetArrayPointer(ele_)[i] * N_VGetArrayPointer(ewt_)[i]);
      if (!(q <= largest)) largest = q, w = i;
    }
    return w;
  }
  static int rhs(sunrealtype t, N_Vector y, N_Vector ydot, void* self_) {
    auto* self = static_cast<CvodeBdf*>(self_);
    try {
      self->f_->stage_at(N_VGetArrayPointer(y), N_VGetArrayPointer(ydot), t);
    } catch (...) {
      self->failure_ = std::current_exception();
      return -1;  // unrecoverable: CVode returns, and step() rethrows
    }
    for (std::size_t i = 0; i < self->n_; ++i)
      if (!std::isfinite(N_VGetArrayPointer(ydot)[i])) return 1;  // recoverable: a smaller step
    return 0;
  }
  /// CVODE's error weights: the reciprocals of the same tolerances as rk45's (error_weight).
  static int weights(N_Vector y, N_Vector ewt, void* self_) {
    const auto* self = static_cast<const CvodeBdf*>(self_);
    const double* x = N_VGetArrayPointer(y);
    double* w = N_VGetArrayPointer(ewt);
    for (std::size_t i = 0; i < self->n_; ++i)
      w[i] = 1 / error_weight(self->o_, i, std::abs(x[i]));
    return 0;
  }
  static void on_error(int, const char*, const char* function, char* msg, void* self_) {
    auto* self = static_cast<CvodeBdf*>(self_);
    self->message_ = std::string(function) + ": " + msg;
  }
  static void check(int flag, const char* what) {
    if (flag < 0)
      throw Error(std::string("bdf: ") + what + " failed (flag " + std::to_string(flag) + ")");
  }

  std::size_t n_;
  Options o_;
  SUNContext ctx_ = nullptr;
  N_Vector y_ = nullptr, dense_ = nullptr, ele_ = nullptr, ewt_ = nullptr;
  SUNMatrix A_ = nullptr;
  SUNLinearSolver ls_ = nullptr;
  void* mem_ = nullptr;
  StageSystem* f_ = nullptr;
  bool restart_ = false;
  Counts base_;  // counts of CVODE's runs before its last reinitialisation
  std::exception_ptr failure_;
  std::string message_;
  double worst_norm_ = 0;
  std::size_t worst_state_ = 0;
};

}  // namespace

std::unique_ptr<VariableStepSolver> make_cvode_bdf(std::size_t n,
                                                   const VariableStepSolver::Options& o) {
  return std::make_unique<CvodeBdf>(n, o);
}

}  // namespace blockflow
