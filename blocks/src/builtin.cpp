#include "blockflow/blocks/builtin.hpp"

namespace blockflow {
namespace builtin {
void register_sources(Registry&);
void register_signals(Registry&);
void register_csv_source(Registry&);
void register_filters(Registry&);
void register_variable_delay(Registry&);
void register_math(Registry&);
void register_continuous(Registry&);
void register_delay(Registry&);
void register_noise(Registry&);
void register_sinks(Registry&);
void register_metrics(Registry&);
}  // namespace builtin

void register_builtin_blocks(Registry& r) {
  builtin::register_sources(r);
  builtin::register_signals(r);
  builtin::register_csv_source(r);
  builtin::register_math(r);
  builtin::register_continuous(r);
  builtin::register_filters(r);
  builtin::register_delay(r);
  builtin::register_variable_delay(r);
  builtin::register_noise(r);
  builtin::register_sinks(r);
  builtin::register_metrics(r);
}

}  // namespace blockflow
