// The check of a plugin file before the dynamic loader maps it. dlopen maps each segment the
// program headers name; a segment that ends past the end of a truncated file is mapped all the
// same, and the first read of it kills the process with SIGBUS. So the headers are read first.
#pragma once

#include <cstdint>
#include <filesystem>
#include <string>

namespace blockflow {

/// What makes `file` something this process cannot load as a shared library, in one line, or ""
/// when nothing does: not a regular file, no ELF header, another class, byte order, type or
/// machine than this runtime's, or program headers, a segment or the section header table that
/// end past the end of the file.
std::string elf_shared_object_problem(const std::filesystem::path& file);

/// The ELF machine (e_machine, an EM_* value) this runtime is built for.
std::uint16_t elf_runtime_machine();

}  // namespace blockflow
