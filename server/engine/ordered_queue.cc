#include "server/engine/ordered_queue.h"

namespace tether {

void OrderedQueue::Push(Measurement m) {
  const absl::Time capture = CaptureTime(m);
  if (capture < released_until_) ++late_;  // dispatched out of order, but not lost
  heap_.push(Entry{capture, next_order_++, std::move(m)});
}

void OrderedQueue::Release(absl::Time now, std::vector<Measurement>* out) {
  while (!heap_.empty() && heap_.top().capture + window_ <= now) {
    released_until_ = std::max(released_until_, heap_.top().capture);
    out->push_back(heap_.top().m);
    heap_.pop();
  }
}

void OrderedQueue::Drain(std::vector<Measurement>* out) {
  Release(absl::InfiniteFuture(), out);
}

}  // namespace tether
