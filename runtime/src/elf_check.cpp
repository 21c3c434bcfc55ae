#include "elf_check.hpp"

#include <elf.h>
#include <fcntl.h>
#include <link.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <vector>

#include "blockflow/file_descriptor.hpp"

namespace blockflow {

namespace {

// This build's own ELF types: ElfW(Ehdr) is Elf64_Ehdr on 64-bit targets, Elf32_Ehdr on 32-bit.
using Ehdr = ElfW(Ehdr);
using Phdr = ElfW(Phdr);
using Shdr = ElfW(Shdr);

constexpr unsigned char kClass = sizeof(void*) == 8 ? ELFCLASS64 : ELFCLASS32;
constexpr unsigned char kData =
    __BYTE_ORDER__ == __ORDER_LITTLE_ENDIAN__ ? ELFDATA2LSB : ELFDATA2MSB;

std::string class_name(unsigned char c) {
  if (c == ELFCLASS32) return "32-bit";
  if (c == ELFCLASS64) return "64-bit";
  return "ELF class " + std::to_string(c);
}

std::string data_name(unsigned char d) {
  if (d == ELFDATA2LSB) return "little-endian";
  if (d == ELFDATA2MSB) return "big-endian";
  return "ELF byte order " + std::to_string(d);
}

std::string machine_name(unsigned m) {
  switch (m) {
    case EM_386:
      return "i386";
    case EM_X86_64:
      return "x86-64";
    case EM_ARM:
      return "ARM";
    case EM_AARCH64:
      return "AArch64";
    case EM_RISCV:
      return "RISC-V";
    case EM_PPC:
      return "PowerPC";
    case EM_PPC64:
      return "PowerPC64";
    case EM_S390:
      return "s390";
    case EM_MIPS:
      return "MIPS";
    case EM_LOONGARCH:
      return "LoongArch";
    case EM_SPARCV9:
      return "SPARC V9";
    default:
      return "machine " + std::to_string(m);
  }
}

/// Reads `n` bytes at `offset`; false on a short read or an error.
bool read_at(int fd, void* buf, std::size_t n, std::uint64_t offset) {
  auto* p = static_cast<char*>(buf);
  while (n > 0) {
    const ssize_t got = ::pread(fd, p, n, static_cast<off_t>(offset));
    if (got < 0 && errno == EINTR) continue;
    if (got <= 0) return false;
    p += got;
    n -= static_cast<std::size_t>(got);
    offset += static_cast<std::uint64_t>(got);
  }
  return true;
}

/// Whether [offset, offset + count * entry) lies within `size` bytes, without overflow.
bool table_fits(std::uint64_t offset, std::uint64_t count, std::uint64_t entry,
                std::uint64_t size) {
  if (offset > size) return false;
  return entry == 0 || count <= (size - offset) / entry;
}

std::string bytes(std::uint64_t n) {
  return std::to_string(n) + (n == 1 ? " byte" : " bytes");
}

}  // namespace

std::uint16_t elf_runtime_machine() {
#if defined(__x86_64__)
  return EM_X86_64;
#elif defined(__i386__)
  return EM_386;
#elif defined(__aarch64__)
  return EM_AARCH64;
#elif defined(__arm__)
  return EM_ARM;
#elif defined(__riscv)
  return EM_RISCV;
#elif defined(__powerpc64__)
  return EM_PPC64;
#elif defined(__powerpc__)
  return EM_PPC;
#elif defined(__s390__)
  return EM_S390;
#else
  // Another architecture: the machine of the running executable.
  static const std::uint16_t machine = [] {
    Ehdr h{};
    const FileDescriptor f{::open("/proc/self/exe", O_RDONLY | O_CLOEXEC)};
    return f.get() >= 0 && read_at(f.get(), &h, sizeof h, 0) ? h.e_machine : std::uint16_t{EM_NONE};
  }();
  return machine;
#endif
}

std::string elf_shared_object_problem(const std::filesystem::path& file) {
  const FileDescriptor f{
      ::open(file.c_str(), O_RDONLY | O_CLOEXEC | O_NONBLOCK)};  // no wait on a FIFO
  if (f.get() < 0) return std::string("cannot open it: ") + std::strerror(errno);
  struct stat st {};
  if (::fstat(f.get(), &st) != 0) return std::string("cannot stat it: ") + std::strerror(errno);
  if (!S_ISREG(st.st_mode)) return "not a regular file";
  const auto size = static_cast<std::uint64_t>(st.st_size);
  if (size == 0) return "not an ELF shared object: the file is empty";

  unsigned char ident[EI_NIDENT] = {};
  if (size < SELFMAG || !read_at(f.get(), ident, SELFMAG, 0) ||
      std::memcmp(ident, ELFMAG, SELFMAG) != 0)
    return "not an ELF shared object: no ELF magic number at its start";
  if (size < EI_NIDENT || !read_at(f.get(), ident, EI_NIDENT, 0))
    return "truncated: the ELF identification needs " + bytes(EI_NIDENT) + ", the file has " +
           bytes(size);
  if (ident[EI_CLASS] != kClass)
    return "built as " + class_name(ident[EI_CLASS]) + " ELF, this runtime is " +
           class_name(kClass);
  if (ident[EI_DATA] != kData)
    return "built " + data_name(ident[EI_DATA]) + ", this runtime is " + data_name(kData);
  Ehdr h{};
  if (size < sizeof h || !read_at(f.get(), &h, sizeof h, 0))
    return "truncated: the ELF header needs " + bytes(sizeof h) + ", the file has " + bytes(size);
  if (h.e_type != ET_DYN)
    return "not an ELF shared object: its ELF type is " +
           std::string(h.e_type == ET_EXEC  ? "an executable (ET_EXEC)"
                       : h.e_type == ET_REL ? "an object file (ET_REL)"
                                            : std::to_string(h.e_type));
  if (h.e_machine != elf_runtime_machine())
    return "built for " + machine_name(h.e_machine) + ", this runtime is " +
           machine_name(elf_runtime_machine());

  // The program headers: the loader maps every segment they name, so each must lie within
  // the file. Their count may be PN_XNUM, the real one then in the first section header.
  std::uint64_t phnum = h.e_phnum;
  Shdr first{};
  const bool has_sections = h.e_shoff != 0;
  if (has_sections && h.e_shentsize != sizeof(Shdr))
    return "bad ELF header: section header entries of " + bytes(h.e_shentsize) + ", not " +
           std::to_string(sizeof(Shdr));
  const bool first_read = has_sections && table_fits(h.e_shoff, 1, sizeof(Shdr), size) &&
                          read_at(f.get(), &first, sizeof first, h.e_shoff);
  if (phnum == PN_XNUM) {
    if (!first_read)
      return "bad ELF header: PN_XNUM program headers and no readable first section header";
    phnum = first.sh_info;
  }
  if (phnum == 0) return "not a loadable ELF shared object: it has no program headers";
  if (h.e_phentsize != sizeof(Phdr))
    return "bad ELF header: program header entries of " + bytes(h.e_phentsize) + ", not " +
           std::to_string(sizeof(Phdr));
  if (!table_fits(h.e_phoff, phnum, sizeof(Phdr), size))
    return "truncated: the program header table (" + std::to_string(phnum) + " entries at byte " +
           std::to_string(h.e_phoff) + ") ends past the end of the file, which has " + bytes(size);
  std::vector<Phdr> ph(phnum);
  if (!read_at(f.get(), ph.data(), ph.size() * sizeof(Phdr), h.e_phoff))
    return "cannot read its program headers";
  bool loadable = false;
  for (std::size_t i = 0; i < ph.size(); ++i) {
    const std::uint64_t offset = ph[i].p_offset, filesz = ph[i].p_filesz;
    if (offset > size || filesz > size - offset)
      return "truncated: segment " + std::to_string(i) + " ends at byte " +
             (filesz > UINT64_MAX - offset ? std::string("2^64 or later")
                                           : std::to_string(offset + filesz)) +
             ", the file has " + bytes(size);
    if (ph[i].p_type == PT_LOAD) loadable = true;
  }
  if (!loadable) return "not a loadable ELF shared object: it has no PT_LOAD segment";

  // The section header table, when there is one: the loader does not read it, but a file cut
  // short there is still not the library that was built.
  if (has_sections) {
    if (!first_read)
      return "truncated: the section header table starts at byte " + std::to_string(h.e_shoff) +
             ", the file has " + bytes(size);
    // With 0 in e_shnum, the first section header's size holds the count (>= SHN_LORESERVE).
    const std::uint64_t shnum = h.e_shnum != 0 ? h.e_shnum : first.sh_size;
    if (!table_fits(h.e_shoff, shnum, sizeof(Shdr), size))
      return "truncated: the section header table (" + std::to_string(shnum) + " entries at byte " +
             std::to_string(h.e_shoff) + ") ends past the end of the file, which has " +
             bytes(size);
  }
  return "";
}

}  // namespace blockflow
