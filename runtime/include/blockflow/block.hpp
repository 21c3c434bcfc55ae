// The one stepping interface that every built-in block and every plugin block implements.
//
// A block type declares its ports once, in its registration (BlockType::inputs and outputs:
// name, width rule, feedthrough, doc); every block of the type gets them, and its constructor
// only sets what depends on the parameters (a width, a feedthrough) by the port's place. It
// declares its number of continuous states. The runtime calls, in the split of Simulink
// S-functions and Drake's LeafSystem:
//
//   outputs(t, x, u) -> y        at every major step and at every solver stage,
//   derivatives(t, x, u) -> dx   at every solver stage (blocks with states only),
//   update(t, x, u)              discrete behaviour (noise draws, sink recording, a sampled
//                                estimator's measurement): at every major step, or, for a block
//                                that declares periodic work (declare_periodic_update), only at
//                                its sample hits, whose clock the runtime keeps.
//
// Blocks never integrate their own states: the runtime owns one contiguous state vector for the
// whole diagram. Public entry points are non-virtual and forward to protected do_* hooks.
#pragma once

#include <algorithm>
#include <array>
#include <bit>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <filesystem>
#include <functional>
#include <limits>
#include <memory>
#include <new>
#include <optional>
#include <span>
#include <string>
#include <string_view>
#include <type_traits>
#include <vector>

#include <nlohmann/json.hpp>

#include "blockflow/error.hpp"
#include "blockflow/input_history.hpp"
#include "blockflow/params.hpp"

namespace blockflow {

/// The rounding of a double signal carried through a block's arithmetic, relative to the signal:
/// a state whose StateScale::rounding is r is known to no better than kRoundingFloor r.
inline constexpr double kRoundingFloor = 16 * std::numeric_limits<double>::epsilon();

/// How one state of a block stands to the error control (Block::declare_state_scales). The
/// default, {1, 1}, is a state whose errors count as they are.
struct StateScale {
  /// How much the block's gains amplify the rounding of its signal into this state: the state is
  /// known to no better than kRoundingFloor * rounding, and no solver asks for more (the
  /// high-gain chain's x_i: R^(i-1)).
  double rounding = 1;
  /// What this state's tolerance is multiplied by: a local error of `weight` here disturbs the
  /// block's outputs as much as one of 1 in a state of weight 1 (the high-gain chain passes a
  /// local error of x_j to x_n times R^(n-1-j), so x_j's weight is R^(j+1-n)).
  double weight = 1;
};

using Vec = std::span<double>;
using ConstVec = std::span<const double>;

/// Width of a port that takes its width from the signal that drives it.
inline constexpr int kInherit = 0;
/// The "width" of a declared output that a block leaves out with its parameters (sine's `dy`
/// without `derivatives`); only the last outputs may be left out.
inline constexpr int kNoPort = -2;

struct PortSpec {
  std::string name;
  int width = kInherit;     ///< > 0 fixed; kInherit: decided by width propagation
  bool feedthrough = true;  ///< inputs only: y depends on this input at the same instant
};

/// The memory a run may take for what grows with its input, BuildOptions::max_buffer_bytes
/// (`--max-buffer-mb`) in all: delay histories, recordings and their column names, tables read
/// from files or parameters, realisations, the diagram's signals and states. The build charges
/// it as blocks are made and configured; each block asks, before it allocates, whether what is
/// left holds its need, and charges it. Build time only: a run allocates nothing more.
class MemoryBudget {
 public:
  explicit MemoryBudget(std::size_t limit) : limit_(limit) {}
  std::size_t limit() const { return limit_; }
  std::size_t used() const { return used_; }
  std::size_t remaining() const { return limit_ - used_; }
  /// Whether `bytes` more fit in what is left (false for NaN).
  bool fits(double bytes) const { return bytes <= static_cast<double>(remaining()); }
  /// "" when `bytes` more fit; otherwise why not, to follow what needs them ("needs a history
  /// buffer of 512 MiB, "): "more than the 600 MiB limit (--max-buffer-mb)" when nothing is
  /// charged yet, else "and the signals and the blocks before it already take 100 MiB: 612 MiB
  /// in all, more than the 600 MiB limit (--max-buffer-mb)", `others` naming what took them.
  std::string refusal(double bytes,
                      std::string_view others = "the signals and the blocks before it") const {
    if (fits(bytes)) return {};
    const std::string limit =
        "more than the " + mebibytes(limit_) + " limit (" + std::string(kBufferLimitOption) + ")";
    if (used_ == 0) return limit;
    return "and " + std::string(others) + " already take " + mebibytes(used_) + ": " +
           mebibytes(static_cast<double>(used_) + bytes) + " in all, " + limit;
  }
  /// Takes `bytes` that fit (refusal() said so).
  void charge(double bytes) {
    BLOCKFLOW_ASSERT(fits(bytes));
    used_ += std::min(remaining(), static_cast<std::size_t>(std::max(bytes, 0.0)));
  }

 private:
  std::size_t limit_;
  std::size_t used_ = 0;
};

/// The run's time grid and limits, fixed when the diagram is built.
struct BuildInfo {
  double t_start = 0;
  double t_end = 0;
  /// The fixed major step, s; under a variable-step solver the first step tried, which also
  /// sizes the histories of the delays (4 samples per dt of their span).
  double dt = 0;
  std::int64_t steps = 0;  ///< number of major steps, (t_end - t_start) / dt (fixed step only)
  /// The solver takes steps of its own choosing (rk45, bdf): there is no grid of dt, and a
  /// block reads its inputs' past by time (InputHistory::interpolate_time).
  bool variable_step = false;
  std::filesystem::path output_dir = ".";     ///< where sinks write
  std::filesystem::path input_dir = ".";      ///< where sources read (the graph file's folder)
  std::size_t max_buffer_bytes = 1ull << 30;  ///< the limit of `budget`, for messages
  bool allow_outside_paths = false;  ///< let sinks and sources leave output_dir / input_dir
  /// Sinks keep their rows in memory (Sink::recording()) instead of writing files: a run for
  /// an API that hands the recordings over (the Python module), which writes nothing.
  bool in_memory = false;
  /// What is left of max_buffer_bytes for the whole run, charged by every block that allocates
  /// with its input; nullptr outside Diagram::build (a block made on its own), where each block
  /// is held to max_buffer_bytes alone. Use buffer_refusal() and charge_buffer().
  MemoryBudget* budget = nullptr;

  /// "" when `bytes` more fit in the run's buffers, else why not (MemoryBudget::refusal).
  std::string buffer_refusal(double bytes) const {
    return budget ? budget->refusal(bytes) : MemoryBudget(max_buffer_bytes).refusal(bytes);
  }
  /// Charges `bytes` that buffer_refusal() accepted to the run's budget.
  void charge_buffer(double bytes) const {
    if (budget) budget->charge(bytes);
  }
};

/// A block's periodic discrete work, kept by the runtime's clock (Drake's periodic discrete
/// update events, Simulink's sample times): update() runs at t_start + offset + j period, j = 0,
/// 1, ..., and at no other time. A fixed-step run needs period and offset to be whole multiples
/// of dt (the build refuses them otherwise, naming the block and `param`); a variable-step run
/// ends a step at every hit.
struct PeriodicUpdate {
  double period = 0;  ///< s, > 0
  double offset = 0;  ///< s, >= 0: the first hit's time after t_start
  /// At a hit, update() runs just before the block's outputs at that time, which then see its
  /// result (a sampled estimator measuring its input at the sample: its inputs must be direct
  /// feedthrough); otherwise after every output at that time (a sink's row, a noise draw for
  /// the coming period).
  bool before_outputs = false;
  /// The update only reads the diagram (a sink's row, a metric's sample) and changes nothing
  /// that outputs or derivatives see: a variable-step run makes it between its steps, at the
  /// state the solver's dense output gives there, instead of ending a step at every hit.
  bool samples_only = false;
  std::string param = "period";  ///< the parameter that sets the period, for messages
};

class Block;
struct BlockType;

/// What configure() is told about the block's place in the diagram.
struct Configuration {
  std::span<const int> input_widths;
  std::span<const int> output_widths;
  std::span<const std::string> input_sources;  ///< "<block>.<port>" driving each input
  const BuildInfo* build = nullptr;
  /// Another block of the diagram by id (nullptr if none), e.g. to read a filter's group delay.
  /// Valid during configure() only. Blocks are configured in the order of the graph's ids.
  std::function<const Block*(const std::string& id)> find_block;
  /// Claims a file the block will write (a sink's output): returns who claimed it first (e.g.
  /// "block 's1'", "/plots/0/out", "the run's metrics report"), or "" when it was free and is
  /// now this block's. A block refuses its parameter when the file is taken. Valid during
  /// configure() only.
  std::function<std::string(const std::filesystem::path& file)> claim_output;
  /// The JSON pointer of the connection that drives input `port` ("/connections/3"), for
  /// errors about that signal (a width that does not fit). Valid during configure() only.
  std::function<std::string(std::size_t port)> input_pointer;
  /// Declares that the block reads `file` (a source's data), named by its parameter `param`:
  /// the build refuses the graph when a block of the run writes that file, which would replace
  /// the data with the run's output. Valid during configure() only.
  std::function<void(const std::filesystem::path& file, const std::string& param)> reads_file;

  /// Throws GraphError at the connection driving input `port` of the block whose graph is
  /// `file` (Params::file()).
  [[noreturn]] void fail_input(const std::string& file, std::size_t port,
                               const std::string& message) const {
    throw GraphError(file, input_pointer ? input_pointer(port) : std::string(), message);
  }
};

/// Read-only view of a block's inputs: u[i] is the signal driving input port i.
class Inputs {
 public:
  Inputs() = default;
  Inputs(const ConstVec* ports, std::size_t n) : ports_(ports), n_(n) {}
  ConstVec operator[](std::size_t i) const { return ports_[i]; }
  std::size_t size() const { return n_; }

 private:
  const ConstVec* ports_ = nullptr;
  std::size_t n_ = 0;
};

/// Writable view of a block's outputs: y[j] is output port j's slot in the signal buffer.
class Outputs {
 public:
  Outputs() = default;
  Outputs(const Vec* ports, std::size_t n) : ports_(ports), n_(n) {}
  Vec operator[](std::size_t i) const { return ports_[i]; }
  std::size_t size() const { return n_; }

 private:
  const Vec* ports_ = nullptr;
  std::size_t n_ = 0;
};

/// Rows recorded in memory by a sink (row-major: rows() x columns.size()).
struct Recording {
  std::vector<std::string> columns;  ///< "t" first, then one per recorded scalar
  std::vector<double> data;
  std::size_t rows() const { return columns.empty() ? 0 : data.size() / columns.size(); }
  double at(std::size_t row, std::size_t col) const { return data[row * columns.size() + col]; }
  /// Index of a column by name; throws Error when absent.
  std::size_t column(const std::string& name) const;
};

enum class RunStatus { kCompleted, kFailed, kInterrupted };

struct BlockCall;

/// Makes the call `*c` of the stepping loop, or the batch of c->run calls that starts at it:
/// outputs, or derivatives into dx. When there are several, sets `current` to the node of the
/// call that throws. Block::call_function gives the runtime one for each block and kind.
using CallFunction = void (*)(const BlockCall* c, double t, const double* x, double* dx,
                              std::size_t& current);

/// One call of the stepping loop, as the runtime keeps it: the function that makes it, a block,
/// its port views and its states' place in the diagram's state vector. The loop walks
/// contiguous arrays of these and calls each one's `fn`. make_block<B> compiles this layout and
/// the call protocol into plugins: changing either needs a new kPluginAbiVersion.
struct BlockCall {
  CallFunction fn = nullptr;
  Block* block = nullptr;
  const ConstVec* in = nullptr;
  const Vec* out = nullptr;
  std::uint32_t n_in = 0, n_out = 0;
  std::uint32_t x_offset = 0, nx = 0;  // the builder refuses 2^32 states or blocks
  std::uint32_t node = 0;              ///< the block's index in the diagram, for error messages
  /// At the first call of a batch: how many calls, from this one on, the runtime makes as one
  /// batch; 1 elsewhere.
  std::uint32_t run = 1;

  ConstVec x(const double* states) const { return {states + x_offset, nx}; }
  Inputs inputs() const { return {in, n_in}; }
  Outputs outputs() const { return {out, n_out}; }
  Vec dx(double* derivatives) const { return {derivatives + x_offset, nx}; }
};
// 56 bytes on 64-bit targets (7 x 8).
static_assert(sizeof(void*) != 8 || sizeof(BlockCall) == 56);

/// Whether a diagram places its blocks one after another in storage of its own (Block's
/// operator new). Not under AddressSanitizer: there every block comes from the heap, so that a
/// use after free or an overrun between blocks is still caught; the arena would hide both.
#if defined(__SANITIZE_ADDRESS__)
inline constexpr bool kBlocksInArena = false;
#elif defined(__has_feature)
#if __has_feature(address_sanitizer)
inline constexpr bool kBlocksInArena = false;
#else
inline constexpr bool kBlocksInArena = true;
#endif
#else
inline constexpr bool kBlocksInArena = true;
#endif

class Block {
 public:
  virtual ~Block() = default;
  Block() = default;
  Block(const Block&) = delete;
  Block& operator=(const Block&) = delete;

  /// Blocks that a diagram builds are placed by the runtime one after another in the diagram's
  /// own storage, so that the stepping loop walks them like an array; blocks made outside a build
  /// come from the heap. Either way `delete` (BlockPtr) is right.
  static void* operator new(std::size_t size);
  static void* operator new(std::size_t size, std::align_val_t align);
  static void operator delete(void* p) noexcept;
  static void operator delete(void* p, std::align_val_t align) noexcept;

  // ---- structure, read by the builder -------------------------------------------------------
  const std::vector<PortSpec>& input_ports() const { return structure_->inputs; }
  const std::vector<PortSpec>& output_ports() const { return structure_->outputs; }
  /// Number of continuous states; valid after configure().
  std::size_t num_states() const { return structure_->num_states; }
  /// True when update() does something (the runtime skips the call otherwise).
  bool has_update() const { return structure_->has_update || structure_->periodic.has_value(); }
  /// The block's periodic work (declare_periodic_update), or nullopt: update() at every major
  /// step when has_update(). Valid after configure().
  const std::optional<PeriodicUpdate>& periodic_update() const { return structure_->periodic; }
  /// The longest step a variable-step solver may take for this block (a delay: its shortest
  /// delay, so that a stage never reads a past not yet computed); infinity when any.
  double max_step() const { return structure_->max_step; }
  /// Why the block needs a fixed-step solver ("" when it does not): the build refuses a
  /// variable-step run with it, quoting this.
  const std::string& fixed_step_only() const { return structure_->fixed_step_only; }
  /// State i's standing in the error control: {1, 1} unless the block declared another
  /// (declare_state_scales).
  StateScale state_scale(std::size_t i) const {
    return i < structure_->state_scales.size() ? structure_->state_scales[i] : StateScale{};
  }
  /// An input that the runtime records for the block (record_input()).
  struct RecordedInput {
    std::size_t port;
    InputHistory* history;
  };
  /// The inputs the runtime records, in the order the block asked.
  std::span<const RecordedInput> recorded_inputs() const { return structure_->recorded; }
  /// The first of this block's states that output port `port` is, element for element
  /// (outputs() writes x[s], x[s + 1], ... there), or nullopt. Valid after configure(). The
  /// runtime has the readers of such outputs read the states themselves (the major step's, or
  /// the solver stage's), and does not call outputs() of a block all of whose outputs are states.
  std::optional<std::size_t> output_states(std::size_t port) const {
    if (port >= structure_->output_states.size() || structure_->output_states[port] == kNoStates)
      return std::nullopt;
    return structure_->output_states[port];
  }

  /// Fills unknown (0) output widths from known ones. Called repeatedly until nothing changes.
  /// The default: every inherited port of the block shares one width.
  void propagate_widths(std::span<const int> in, std::span<int> out) const {
    do_propagate_widths(in, out);
  }
  /// Widths are final; size buffers and declare states. @throws GraphError on bad widths.
  void configure(const Configuration& c) { do_configure(c); }

  // ---- running ------------------------------------------------------------------------------
  /// Start of a run: write initial continuous states into x0, reset all discrete behaviour.
  void initialize(double t0, Vec x0) { do_initialize(t0, x0); }
  void outputs(double t, ConstVec x, Inputs u, Outputs y) { do_outputs(t, x, u, y); }
  void derivatives(double t, ConstVec x, Inputs u, Vec dx) { do_derivatives(t, x, u, dx); }
  void update(double t, ConstVec x, Inputs u) { do_update(t, x, u); }
  /// The function the stepping loop calls to make this block's outputs() (or derivatives()) call,
  /// or with `batch`, a run of such calls to consecutive blocks of this block's type; nullptr
  /// for `batch` when the type does not batch. A block made by make_block<B> has functions of
  /// its type that call B's hooks directly, without a virtual call, and loop over runs of B; a
  /// block made otherwise goes through its virtual hooks, one call at a time.
  CallFunction call_function(bool derivatives, bool batch) const {
    return do_call_function(derivatives, batch);
  }
  /// End of a run; sinks close their files (renamed into place only when completed).
  void finish(RunStatus status) { do_finish(status); }

 protected:
  /// From the constructor: the width of input `port` (its name in the type's BlockType::inputs),
  /// where the declaration's width rule is the block's to apply; kInherit: the driving signal's.
  void set_input_width(std::string_view port, int width) {
    structure_->pending.push_back({Pending::kInputWidth, std::string(port), width});
  }
  /// From the constructor: the same for output `port`; kNoPort leaves it out (only the last
  /// outputs may be left out).
  void set_output_width(std::string_view port, int width) {
    structure_->pending.push_back({Pending::kOutputWidth, std::string(port), width});
  }
  /// From the constructor: whether input `port` feeds through to the outputs, where that
  /// depends on the parameters (the declaration's `feedthrough` otherwise).
  void set_feedthrough(std::string_view port, bool feedthrough) {
    structure_->pending.push_back({Pending::kFeedthrough, std::string(port), feedthrough ? 1 : 0});
  }
  // Ports are named: a place in the declaration (set_output_width(0, ...)) is refused at compile
  // time, where a 0 would otherwise become an empty name.
  void set_input_width(int, int) = delete;
  void set_output_width(int, int) = delete;
  void set_feedthrough(int, bool) = delete;
  void declare_output_states(int, std::size_t) = delete;
  void record_input(int, InputHistory&) = delete;
  /// For a type whose inputs come from a parameter (BlockType::variable_ports: csv_sink's
  /// `inputs`, sum's `signs`): declares the next input.
  std::size_t declare_input(std::string name, int width = kInherit, bool feedthrough = true) {
    structure_->inputs.push_back({std::move(name), width, feedthrough});
    return structure_->inputs.size() - 1;
  }
  void declare_states(std::size_t n) { structure_->num_states = n; }
  /// Output `port` (by name) is the states from `first` on, element for element (once the states
  /// are declared, in the constructor or configure()). Such a port needs no outputs() code: the
  /// default do_outputs writes every port declared so (for callers outside a diagram; inside
  /// one, its readers read the states in place).
  void declare_output_states(std::string_view port, std::size_t first);
  void declare_update() { structure_->has_update = true; }
  /// From configure(): update() runs only at the hits of `p` (PeriodicUpdate), whose clock the
  /// runtime keeps; the block keeps no sample clock, counts no steps and checks no multiple of
  /// dt itself.
  void declare_periodic_update(PeriodicUpdate p) { structure_->periodic = std::move(p); }
  /// From configure(): a variable-step solver takes steps of at most `h` s.
  void declare_max_step(double h) { structure_->max_step = std::min(structure_->max_step, h); }
  /// From configure(): the block needs a fixed step, and `why` says so to the user ("`every`
  /// counts steps: give `period` in seconds").
  void require_fixed_step(std::string why) { structure_->fixed_step_only = std::move(why); }
  /// From the constructor or configure(): how much rounding state i carries and how its errors
  /// reach the block's outputs (StateScale), for a block whose gains make its states differ in
  /// size by orders of magnitude. The variable-step solvers' tolerance of state i is
  /// max(weight (atol + rtol |x_i|), kRoundingFloor rounding), and the fixed-step accuracy
  /// estimate counts no error below the rounding: one rtol and atol then mean the same for the
  /// outputs of every block.
  void declare_state_scales(std::vector<StateScale> scales) {
    structure_->state_scales = std::move(scales);
  }
  /// From configure(), once `history` is sized: the runtime keeps input `port` in `history`,
  /// emptied at the start of each run and given the input's value at every major step (after
  /// the updates), and outputs() read it (InputHistory::interpolate). The block needs no
  /// update() for that, and the runtime knows from the reads when a new sample changes the
  /// outputs at the time it was taken (input_history.hpp). `history` is the block's member.
  void record_input(std::string_view port, InputHistory& history) {
    record_input(input_index(port), history);
  }

 private:
  void record_input(std::size_t port, InputHistory& history) {
    for (RecordedInput& r : structure_->recorded)
      if (r.port == port) {  // configured again
        r.history = &history;
        return;
      }
    structure_->recorded.push_back({port, &history});
  }

 protected:
  virtual void do_propagate_widths(std::span<const int> in, std::span<int> out) const;
  virtual void do_configure(const Configuration&) {}
  virtual void do_initialize(double /*t0*/, Vec /*x0*/) {}
  /// The default writes the ports declared as states (declare_output_states) and nothing else.
  virtual void do_outputs(double t, ConstVec x, Inputs u, Outputs y);
  virtual void do_derivatives(double /*t*/, ConstVec /*x*/, Inputs /*u*/, Vec /*dx*/) {}
  virtual void do_update(double /*t*/, ConstVec /*x*/, Inputs /*u*/) {}
  virtual void do_finish(RunStatus) {}

 private:
  template <class B>
  friend class DirectCalls;
  friend struct BlockType;
  /// Gives the block the ports that `type` declares, with the widths that their rules take from
  /// `params` and what the constructor set (BlockType::make). @throws Error when the block and its
  /// declaration do not agree.
  void adopt_ports(const BlockType& type, const Params& params);
  /// What the constructor set about a port by its name, applied by adopt_ports.
  struct Pending {
    enum Kind { kInputWidth, kOutputWidth, kFeedthrough, kOutputStates } kind;
    std::string port;
    std::int64_t value;
  };
  static constexpr int kNotSet = -1;
  std::size_t output_index(std::string_view port) const;
  std::size_t input_index(std::string_view port) const;
  /// Calls through the virtual hooks, one block at a time; make_block<B> replaces them with
  /// direct calls of B's hooks and loops over runs of B.
  virtual CallFunction do_call_function(bool derivatives, bool batch) const;

  static constexpr std::size_t kNoStates = static_cast<std::size_t>(-1);
  /// What the builder reads of the block and the stepping loop does not: ports, states,
  /// updates, limits. Kept out of the block's object, so that the object holds little besides
  /// its type's own members, right after the vtable and this pointer: the blocks of a diagram lie
  /// one after another in its storage (block_arena.cpp), and a run of calls, which reads only
  /// those members, then walks them as a dense array (on a chain of 10 000 first-order
  /// lowpasses, 200 bytes a block instead of 464).
  struct Structure {
    std::vector<Pending> pending;
    bool adopted = false;  // the ports are the type's: names resolve at once
    std::vector<PortSpec> inputs, outputs;
    std::vector<std::size_t> output_states;  // per output port: its first state, or kNoStates
    std::size_t num_states = 0;
    std::vector<RecordedInput> recorded;
    bool has_update = false;
    std::optional<PeriodicUpdate> periodic;
    double max_step = HUGE_VAL;
    std::string fixed_step_only;
    std::vector<StateScale> state_scales;
  };
  std::unique_ptr<Structure> structure_ = std::make_unique<Structure>();
};

inline CallFunction Block::do_call_function(bool derivatives, bool batch) const {
  if (batch) return nullptr;
  if (derivatives)
    return [](const BlockCall* c, double t, const double* x, double* dx, std::size_t&) {
      c->block->derivatives(t, c->x(x), c->inputs(), c->dx(dx));
    };
  return [](const BlockCall* c, double t, const double* x, double*, std::size_t&) {
    c->block->outputs(t, c->x(x), c->inputs(), c->outputs());
  };
}

inline void Block::do_outputs(double, ConstVec x, Inputs, Outputs y) {
  for (std::size_t p = 0; p < y.size() && p < structure_->output_states.size(); ++p)
    if (structure_->output_states[p] != kNoStates)
      std::copy_n(x.data() + structure_->output_states[p], y[p].size(), y[p].data());
}

inline void Block::do_propagate_widths(std::span<const int> in, std::span<int> out) const {
  int w = 0;
  for (std::size_t i = 0; i < in.size() && w == 0; ++i)
    if (structure_->inputs[i].width == kInherit) w = in[i];
  if (w == 0) return;
  for (std::size_t j = 0; j < out.size(); ++j)
    if (out[j] == 0 && structure_->outputs[j].width == kInherit) out[j] = w;
}

/// Owns a block and keeps alive whatever its code lives in (a plugin's shared library): the
/// block is destroyed first, then the library reference is dropped.
struct BlockDeleter {
  std::shared_ptr<const void> keep_alive;
  void operator()(Block* b) const noexcept { delete b; }
};
using BlockPtr = std::unique_ptr<Block, BlockDeleter>;

/// A block of type B as make_block<B> makes it: B itself, with call functions that call B's own
/// hooks (qualified, so without a virtual call: the compiler inlines them into the function the
/// stepping loop calls) and make a run of consecutive blocks of type B as one loop. Nothing for
/// the author of B to write: any block type gets this by being made with make_block.
template <class B>
class DirectCalls final : public B {
 public:
  template <class... Args>
  explicit DirectCalls(Args&&... args) : B(std::forward<Args>(args)...) {}

 private:
  CallFunction do_call_function(bool derivatives, bool batch) const override {
    if (derivatives) return batch ? &derivatives_run : &derivatives_one;
    return batch ? &outputs_run : &outputs_one;
  }

  [[gnu::always_inline]] static void outputs_of(const BlockCall* c, double t, const double* x) {
    static_cast<DirectCalls*>(c->block)->B::do_outputs(t, c->x(x), c->inputs(), c->outputs());
  }
  [[gnu::always_inline]] static void derivatives_of(const BlockCall* c, double t, const double* x,
                                                    double* dx) {
    static_cast<DirectCalls*>(c->block)->B::do_derivatives(t, c->x(x), c->inputs(), c->dx(dx));
  }
  static void outputs_one(const BlockCall* c, double t, const double* x, double*, std::size_t&) {
    outputs_of(c, t, x);
  }
  static void derivatives_one(const BlockCall* c, double t, const double* x, double* dx,
                              std::size_t&) {
    derivatives_of(c, t, x, dx);
  }
  // A run stores no node per call: a call that throws names its node here.
  static void outputs_run(const BlockCall* c, double t, const double* x, double*,
                          std::size_t& current) {
    const BlockCall* const end = c + c->run;
    try {
      for (; c != end; ++c)
        outputs_of(c, t, x);
    } catch (...) {
      current = c->node;
      throw;
    }
  }
  static void derivatives_run(const BlockCall* c, double t, const double* x, double* dx,
                              std::size_t& current) {
    const BlockCall* const end = c + c->run;
    try {
      for (; c != end; ++c)
        derivatives_of(c, t, x, dx);
    } catch (...) {
      current = c->node;
      throw;
    }
  }
};

/// Makes a block of type B from `args` (B's constructor's). The runtime calls the hooks of a
/// block made this way directly, and runs of such blocks as one loop (DirectCalls<B>). B derives
/// from Block, is not final (the runtime's class derives from it) and declares its hooks
/// protected or public.
template <class B, class... Args>
BlockPtr make_block(Args&&... args) {
  static_assert(std::is_base_of_v<Block, B>, "make_block<B>: B derives from blockflow::Block");
  static_assert(!std::is_final_v<B>,
                "make_block<B>: B must not be final: the runtime derives from B to call its "
                "hooks directly (see docs/writing-a-plugin.md)");
  return BlockPtr(new DirectCalls<B>(std::forward<Args>(args)...));
}

}  // namespace blockflow
