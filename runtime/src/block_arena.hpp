// Where a diagram's blocks live: while a BlockArena::Scope is active on a thread, Block's
// operator new places blocks one after another in the arena's chunks, so blocks built in
// sequence (a chain, a row of filters) sit next to each other in memory, and the stepping loop
// walks them like an array. The arena frees its chunks as a whole; the diagram destroys every
// block in it first.
#pragma once

#include <cstddef>
#include <memory>
#include <vector>

namespace blockflow {

class BlockArena {
 public:
  BlockArena() = default;
  BlockArena(const BlockArena&) = delete;
  BlockArena& operator=(const BlockArena&) = delete;
  ~BlockArena();

  /// `size` bytes at a multiple of `align` (a power of two, at most kChunkAlign).
  std::byte* allocate(std::size_t size, std::size_t align);

  /// Makes `arena` the one Block's operator new uses on this thread, until the scope ends.
  class Scope {
   public:
    explicit Scope(BlockArena& arena);
    ~Scope();
    Scope(const Scope&) = delete;
    Scope& operator=(const Scope&) = delete;

   private:
    BlockArena* previous_;
  };

  static constexpr std::size_t kChunk = std::size_t{64} << 10;
  static constexpr std::size_t kChunkAlign = 64;

 private:
  struct Free {
    void operator()(std::byte* p) const;
  };
  std::vector<std::unique_ptr<std::byte, Free>> chunks_;
  std::byte* next_ = nullptr;
  std::size_t left_ = 0;
};

}  // namespace blockflow
