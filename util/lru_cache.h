// A cache of shared values under a byte budget, least recently used dropped
// first. For per-image work reused across an image's pairs (grey pyramids for
// refinement, the network's feature pyramids): exhaustive matching revisits
// every image N - 1 times. Not thread-safe.
#pragma once

#include <cstdint>
#include <functional>
#include <map>
#include <memory>

namespace rgm {

template <typename Key, typename Value>
class LruCache {
 public:
  // bytes(value): what a value costs against the budget. At least
  // `min_entries` stay however large they are (a pair needs both images).
  LruCache(int64_t budget_bytes, std::function<int64_t(const Value&)> bytes, size_t min_entries = 2)
      : budget_(budget_bytes), bytes_of_(std::move(bytes)), min_entries_(min_entries) {}

  // The value of `key`, made by make() when not kept.
  std::shared_ptr<const Value> Get(const Key& key, const std::function<Value()>& make) {
    if (auto hit = Find(key)) return hit;
    return Put(key, make());
  }

  // The kept value of `key`, or null.
  std::shared_ptr<const Value> Find(const Key& key) {
    ++clock_;
    auto it = entries_.find(key);
    if (it == entries_.end()) return nullptr;
    it->second.used = clock_;
    ++hits_;
    return it->second.value;
  }

  std::shared_ptr<const Value> Put(const Key& key, Value value) {
    ++clock_;
    ++misses_;
    auto shared = std::make_shared<const Value>(std::move(value));
    auto it = entries_.find(key);
    if (it != entries_.end()) bytes_ -= it->second.bytes;
    const int64_t b = bytes_of_(*shared);
    entries_[key] = {shared, b, clock_};
    bytes_ += b;
    while (bytes_ > budget_ && entries_.size() > min_entries_) {
      auto oldest = entries_.begin();
      for (auto e = entries_.begin(); e != entries_.end(); ++e) {
        if (e->second.used < oldest->second.used) oldest = e;
      }
      bytes_ -= oldest->second.bytes;
      entries_.erase(oldest);
    }
    return shared;
  }

  int64_t bytes() const { return bytes_; }
  size_t size() const { return entries_.size(); }
  int64_t hits() const { return hits_; }
  int64_t misses() const { return misses_; }

 private:
  struct Entry {
    std::shared_ptr<const Value> value;
    int64_t bytes = 0;
    int64_t used = 0;
  };
  int64_t budget_;
  std::function<int64_t(const Value&)> bytes_of_;
  size_t min_entries_;
  int64_t bytes_ = 0, clock_ = 0, hits_ = 0, misses_ = 0;
  std::map<Key, Entry> entries_;
};

}  // namespace rgm
