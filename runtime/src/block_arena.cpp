// Block storage: the arena, and Block's allocation functions. Every block is preceded by a tag
// that says where its memory came from, so one operator delete serves blocks in an arena (whose
// memory goes with the arena) and blocks made outside any (from the heap).
#include "block_arena.hpp"

#include <algorithm>
#include <cstdint>
#include <cstring>
#include <new>

#include "blockflow/block.hpp"

namespace blockflow {
namespace {

thread_local BlockArena* g_current = nullptr;

enum class Origin : std::uint64_t { kHeap = 0x70616568'6b636f6c, kArena = 0x616e6572'6b636f6c };

constexpr std::size_t kMinAlign = __STDCPP_DEFAULT_NEW_ALIGNMENT__;

/// The block's memory: `align` bytes of room (the tag at its end), then the block.
void* place(std::size_t size, std::size_t align) {
  align = std::max(align, kMinAlign);
  BlockArena* arena = kBlocksInArena && align <= BlockArena::kChunkAlign ? g_current : nullptr;
  std::byte* base =
      arena ? arena->allocate(size + align, align)
            : static_cast<std::byte*>(::operator new(size + align, std::align_val_t(align)));
  std::byte* p = base + align;
  const Origin origin = arena ? Origin::kArena : Origin::kHeap;
  std::memcpy(p - sizeof origin, &origin, sizeof origin);
  return p;
}

void release(void* ptr, std::size_t align) noexcept {
  if (!ptr) return;
  align = std::max(align, kMinAlign);
  auto* p = static_cast<std::byte*>(ptr);
  Origin origin;
  std::memcpy(&origin, p - sizeof origin, sizeof origin);
  if (origin == Origin::kHeap) ::operator delete(p - align, std::align_val_t(align));
  // Origin::kArena: the arena releases its chunks after its diagram's blocks are destroyed.
}

}  // namespace

void BlockArena::Free::operator()(std::byte* p) const {
  ::operator delete(p, std::align_val_t(kChunkAlign));
}

BlockArena::~BlockArena() = default;

std::byte* BlockArena::allocate(std::size_t size, std::size_t align) {
  auto skip = static_cast<std::size_t>(-reinterpret_cast<std::uintptr_t>(next_) & (align - 1));
  if (!next_ || skip + size > left_) {
    const std::size_t n = std::max(kChunk, size);
    chunks_.emplace_back(static_cast<std::byte*>(::operator new(n, std::align_val_t(kChunkAlign))));
    next_ = chunks_.back().get();
    left_ = n;
    skip = 0;
  }
  std::byte* p = next_ + skip;
  next_ = p + size;
  left_ -= skip + size;
  return p;
}

BlockArena::Scope::Scope(BlockArena& arena) : previous_(g_current) {
  g_current = &arena;
}
BlockArena::Scope::~Scope() {
  g_current = previous_;
}

void* Block::operator new(std::size_t size) {
  return place(size, kMinAlign);
}
void* Block::operator new(std::size_t size, std::align_val_t align) {
  return place(size, static_cast<std::size_t>(align));
}
void Block::operator delete(void* p) noexcept {
  release(p, kMinAlign);
}
void Block::operator delete(void* p, std::align_val_t align) noexcept {
  release(p, static_cast<std::size_t>(align));
}

}  // namespace blockflow
