// What the solver asks of the blocks: a fixed step at which no decaying mode of a block grows,
// or, for a variable-step solver, blocks that do not need a fixed step.
#pragma once

#include <string>
#include <vector>

#include "assembly.hpp"
#include "blockflow/solver.hpp"

namespace blockflow::assembly {

/// Refuses a step at which the solver makes a decaying mode of a block grow (|R(lambda dt)| >
/// 1 for Re lambda < 0, R the method's stability function): such a run diverges, or stays
/// finite and wrong until it does. The message names the block whose modes need the smallest
/// step, and that step, under which every block's modes decay.
/// @throws GraphError (of graph `file`) at the block.
void check_step_stability(const std::string& file, const Solver& solver,
                          const std::string& solver_name, double dt,
                          const std::vector<DiagramAssembler::Node>& nodes);

/// Refuses, under the variable-step solver `solver_name`, a block that needs a fixed step
/// (Block::fixed_step_only), or that updates at every major step (declare_update without a
/// period: there is no step grid to update on). @throws GraphError at the block.
void check_variable_step(const std::string& file, const std::string& solver_name,
                         const std::vector<DiagramAssembler::Node>& nodes);

}  // namespace blockflow::assembly
