#include "core/dds/endpoints.hpp"

#include <dds/dds.h>

#include <cmath>
#include <utility>

#include "core/dds/dds_error.hpp"
#include "core/dds/wire_conversion.hpp"

namespace stmarray::dds {
namespace {

// Samples taken per dds_take call; loans are returned before the next call.
constexpr std::uint32_t kTakeBatch = 256;

dds_duration_t to_duration(double seconds) {
  if (!(seconds > 0.0)) return 0;
  if (seconds > 1e9) return DDS_INFINITY;
  return static_cast<dds_duration_t>(std::llround(seconds * 1e9));
}

void delete_entity(EntityHandle& entity) noexcept {
  // A handle whose parent was deleted first is already gone: dds_delete then reports
  // ALREADY_DELETED / BAD_PARAMETER, which is fine here.
  if (entity > 0) dds_delete(entity);
  entity = 0;
}

// Repeatedly evaluates `ready` (which must read, and so reset, every status in the entity's
// status mask) and waits on `waitset` until it holds or the deadline passes.
template <class Ready>
bool wait_on_status(EntityHandle waitset, double timeout_s, Ready ready) {
  const dds_time_t deadline = dds_time() + to_duration(timeout_s);
  for (;;) {
    if (ready()) return true;
    if (dds_time() >= deadline) return false;
    check_dds(dds_waitset_wait_until(waitset, nullptr, 0, deadline), "dds_waitset_wait_until");
  }
}

InstanceState to_instance_state(dds_instance_state_t state) noexcept {
  switch (state) {
    case DDS_IST_NOT_ALIVE_DISPOSED:
      return InstanceState::disposed;
    case DDS_IST_NOT_ALIVE_NO_WRITERS:
      return InstanceState::no_writers;
    case DDS_IST_ALIVE:
      break;
  }
  return InstanceState::alive;
}

// Returns a reader loan when it goes out of scope, also on exceptions.
class LoanGuard {
 public:
  LoanGuard(EntityHandle reader, void** buffer, std::int32_t count) noexcept
      : reader_(reader), buffer_(buffer), count_(count) {}
  ~LoanGuard() {
    if (count_ > 0) dds_return_loan(reader_, buffer_, count_);
  }
  LoanGuard(const LoanGuard&) = delete;
  LoanGuard& operator=(const LoanGuard&) = delete;

 private:
  EntityHandle reader_;
  void** buffer_;
  std::int32_t count_;
};

// Takes everything from `reader` in batches and hands each (wire sample, info) to `visit`.
template <class Msg, class Visit>
void take_each(EntityHandle reader, Visit visit) {
  using Wire = typename wire::Traits<Msg>::wire_type;
  void* buffer[kTakeBatch];
  dds_sample_info_t info[kTakeBatch];
  for (;;) {
    buffer[0] = nullptr;  // ask Cyclone to lend its own sample memory
    const std::int32_t n =
        check_dds(dds_take(reader, buffer, info, kTakeBatch, kTakeBatch), "dds_take");
    if (n == 0) return;
    LoanGuard guard(reader, buffer, n);
    for (std::int32_t i = 0; i < n; ++i) {
      visit(*static_cast<const Wire*>(buffer[i]), info[i]);
    }
    if (static_cast<std::uint32_t>(n) < kTakeBatch) return;
  }
}

}  // namespace

// --- Topic -----------------------------------------------------------------------------------

template <class Msg>
Topic<Msg>::Topic(const Domain& domain, const QosOptions& options)
    : Topic(domain, TopicTraits<Msg>::name, options) {}

template <class Msg>
Topic<Msg>::Topic(const Domain& domain, std::string name, const QosOptions& options)
    : name_(std::move(name)), options_(options), participant_(domain.participant()) {
  const QosPtr qos = make_qos_ptr(TopicTraits<Msg>::profile, options_);
  topic_ = check_dds(dds_create_topic(participant_, wire::Traits<Msg>::descriptor(), name_.c_str(),
                                      qos.get(), nullptr),
                     "dds_create_topic");
}

template <class Msg>
Topic<Msg>::~Topic() {
  delete_entity(topic_);
}

template <class Msg>
Topic<Msg>::Topic(Topic&& other) noexcept
    : name_(std::move(other.name_)),
      options_(other.options_),
      participant_(other.participant_),
      topic_(std::exchange(other.topic_, 0)) {}

template <class Msg>
Topic<Msg>& Topic<Msg>::operator=(Topic&& other) noexcept {
  if (this != &other) {
    delete_entity(topic_);
    name_ = std::move(other.name_);
    options_ = other.options_;
    participant_ = other.participant_;
    topic_ = std::exchange(other.topic_, 0);
  }
  return *this;
}

// --- Writer ----------------------------------------------------------------------------------

template <class Msg>
struct Writer<Msg>::Scratch {
  typename wire::Traits<Msg>::wire_type sample{};
  typename wire::Traits<Msg>::scratch_type extra{};
};

template <class Msg>
Writer<Msg>::Writer(const Topic<Msg>& topic) : Writer(topic, topic.qos_options()) {}

template <class Msg>
Writer<Msg>::Writer(const Topic<Msg>& topic, const QosOptions& options)
    : scratch_(std::make_unique<Scratch>()) {
  const QosPtr qos = make_qos_ptr(TopicTraits<Msg>::profile, options);
  writer_ = check_dds(dds_create_writer(topic.participant(), topic.handle(), qos.get(), nullptr),
                      "dds_create_writer");
  try {
    check_dds(dds_set_status_mask(writer_, DDS_PUBLICATION_MATCHED_STATUS), "dds_set_status_mask");
    status_waitset_ = check_dds(dds_create_waitset(topic.participant()), "dds_create_waitset");
    check_dds(dds_waitset_attach(status_waitset_, writer_, writer_), "dds_waitset_attach");
  } catch (...) {
    release();
    throw;
  }
}

template <class Msg>
Writer<Msg>::~Writer() {
  release();
}

template <class Msg>
Writer<Msg>::Writer(Writer&& other) noexcept
    : writer_(std::exchange(other.writer_, 0)),
      status_waitset_(std::exchange(other.status_waitset_, 0)),
      scratch_(std::move(other.scratch_)) {}

template <class Msg>
Writer<Msg>& Writer<Msg>::operator=(Writer&& other) noexcept {
  if (this != &other) {
    release();
    writer_ = std::exchange(other.writer_, 0);
    status_waitset_ = std::exchange(other.status_waitset_, 0);
    scratch_ = std::move(other.scratch_);
  }
  return *this;
}

template <class Msg>
void Writer<Msg>::release() noexcept {
  delete_entity(status_waitset_);
  delete_entity(writer_);
}

template <class Msg>
WriteStatus Writer<Msg>::write(const Msg& msg) {
  validate(msg);
  wire::to_wire(msg, scratch_->sample, scratch_->extra);
  const dds_return_t rc = dds_write(writer_, &scratch_->sample);
  if (rc == DDS_RETCODE_TIMEOUT) return WriteStatus::timeout;
  check_dds(rc, "dds_write");
  return WriteStatus::ok;
}

template <class Msg>
void Writer<Msg>::unregister_instance(const Msg& key) {
  wire::to_wire(key, scratch_->sample, scratch_->extra);
  check_dds(dds_unregister_instance(writer_, &scratch_->sample), "dds_unregister_instance");
}

template <class Msg>
void Writer<Msg>::dispose(const Msg& key) {
  wire::to_wire(key, scratch_->sample, scratch_->extra);
  check_dds(dds_dispose(writer_, &scratch_->sample), "dds_dispose");
}

template <class Msg>
MatchedStatus Writer<Msg>::matched_subscriptions() const {
  dds_publication_matched_status_t status{};
  check_dds(dds_get_publication_matched_status(writer_, &status),
            "dds_get_publication_matched_status");
  return MatchedStatus{static_cast<std::int32_t>(status.current_count),
                       static_cast<std::int32_t>(status.total_count)};
}

template <class Msg>
bool Writer<Msg>::wait_for_subscriptions(std::int32_t at_least, double timeout_s) const {
  return wait_on_status(status_waitset_, timeout_s,
                        [&] { return matched_subscriptions().current_count >= at_least; });
}

template <class Msg>
bool Writer<Msg>::wait_for_acks(double timeout_s) const {
  const dds_return_t rc = dds_wait_for_acks(writer_, to_duration(timeout_s));
  if (rc == DDS_RETCODE_TIMEOUT) return false;
  check_dds(rc, "dds_wait_for_acks");
  return true;
}

// --- Reader ----------------------------------------------------------------------------------

template <class Msg>
Reader<Msg>::Reader(const Topic<Msg>& topic) : Reader(topic, topic.qos_options()) {}

template <class Msg>
Reader<Msg>::Reader(const Topic<Msg>& topic, const QosOptions& options) {
  const QosPtr qos = make_qos_ptr(TopicTraits<Msg>::profile, options, QosSide::reader);
  reader_ = check_dds(dds_create_reader(topic.participant(), topic.handle(), qos.get(), nullptr),
                      "dds_create_reader");
  try {
    check_dds(dds_set_status_mask(reader_,
                                  DDS_SUBSCRIPTION_MATCHED_STATUS | DDS_LIVELINESS_CHANGED_STATUS),
              "dds_set_status_mask");
    read_condition_ =
        check_dds(dds_create_readcondition(reader_, DDS_ANY_STATE), "dds_create_readcondition");
    data_waitset_ = check_dds(dds_create_waitset(topic.participant()), "dds_create_waitset");
    check_dds(dds_waitset_attach(data_waitset_, read_condition_, read_condition_),
              "dds_waitset_attach");
    status_waitset_ = check_dds(dds_create_waitset(topic.participant()), "dds_create_waitset");
    check_dds(dds_waitset_attach(status_waitset_, reader_, reader_), "dds_waitset_attach");
  } catch (...) {
    release();
    throw;
  }
}

template <class Msg>
Reader<Msg>::~Reader() {
  release();
}

template <class Msg>
Reader<Msg>::Reader(Reader&& other) noexcept
    : reader_(std::exchange(other.reader_, 0)),
      read_condition_(std::exchange(other.read_condition_, 0)),
      data_waitset_(std::exchange(other.data_waitset_, 0)),
      status_waitset_(std::exchange(other.status_waitset_, 0)) {}

template <class Msg>
Reader<Msg>& Reader<Msg>::operator=(Reader&& other) noexcept {
  if (this != &other) {
    release();
    reader_ = std::exchange(other.reader_, 0);
    read_condition_ = std::exchange(other.read_condition_, 0);
    data_waitset_ = std::exchange(other.data_waitset_, 0);
    status_waitset_ = std::exchange(other.status_waitset_, 0);
  }
  return *this;
}

template <class Msg>
void Reader<Msg>::release() noexcept {
  delete_entity(data_waitset_);
  delete_entity(status_waitset_);
  delete_entity(read_condition_);
  delete_entity(reader_);
}

template <class Msg>
std::size_t Reader<Msg>::take_all(std::vector<Msg>& out) {
  const std::size_t before = out.size();
  take_each<Msg>(reader_, [&](const auto& sample, const dds_sample_info_t& info) {
    if (!info.valid_data) return;
    wire::from_wire(sample, out.emplace_back());
  });
  return out.size() - before;
}

template <class Msg>
std::vector<Msg> Reader<Msg>::take_all() {
  std::vector<Msg> out;
  take_all(out);
  return out;
}

template <class Msg>
std::size_t Reader<Msg>::take_samples(std::vector<Sample<Msg>>& out) {
  const std::size_t before = out.size();
  take_each<Msg>(reader_, [&](const auto& sample, const dds_sample_info_t& info) {
    Sample<Msg>& s = out.emplace_back();
    wire::from_wire(sample, s.data);
    s.valid_data = info.valid_data;
    s.instance_state = to_instance_state(info.instance_state);
    s.source_time_ns = info.source_timestamp;
    s.publication = info.publication_handle;
  });
  return out.size() - before;
}

template <class Msg>
bool Reader<Msg>::wait_for_data(double timeout_s) const {
  const dds_return_t n = check_dds(
      dds_waitset_wait(data_waitset_, nullptr, 0, to_duration(timeout_s)), "dds_waitset_wait");
  return n > 0;
}

template <class Msg>
std::vector<std::uint64_t> Reader<Msg>::matched_publication_handles() const {
  // The count can grow between the two calls; ask again until the array holds them all.
  std::vector<dds_instance_handle_t> handles(8);
  for (;;) {
    const dds_return_t n = check_dds(
        dds_get_matched_publications(reader_, handles.data(), handles.size()),
        "dds_get_matched_publications");
    if (static_cast<std::size_t>(n) <= handles.size()) {
      handles.resize(static_cast<std::size_t>(n));
      return {handles.begin(), handles.end()};
    }
    handles.resize(static_cast<std::size_t>(n) + 8);
  }
}

template <class Msg>
MatchedStatus Reader<Msg>::matched_publications() const {
  dds_subscription_matched_status_t status{};
  check_dds(dds_get_subscription_matched_status(reader_, &status),
            "dds_get_subscription_matched_status");
  return MatchedStatus{static_cast<std::int32_t>(status.current_count),
                       static_cast<std::int32_t>(status.total_count)};
}

template <class Msg>
LivelinessStatus Reader<Msg>::liveliness() const {
  dds_liveliness_changed_status_t status{};
  check_dds(dds_get_liveliness_changed_status(reader_, &status),
            "dds_get_liveliness_changed_status");
  return LivelinessStatus{static_cast<std::int32_t>(status.alive_count),
                          static_cast<std::int32_t>(status.not_alive_count)};
}

template <class Msg>
bool Reader<Msg>::wait_for_publications(std::int32_t at_least, double timeout_s) const {
  return wait_on_status(status_waitset_, timeout_s, [&] {
    liveliness();  // resets the other status in the mask so the waitset can block
    return matched_publications().current_count >= at_least;
  });
}

template <class Msg>
bool Reader<Msg>::wait_for_alive_writers_at_least(std::int32_t n, double timeout_s) const {
  return wait_on_status(status_waitset_, timeout_s, [&] {
    matched_publications();
    return liveliness().alive_count >= n;
  });
}

template <class Msg>
bool Reader<Msg>::wait_for_alive_writers_at_most(std::int32_t n, double timeout_s) const {
  return wait_on_status(status_waitset_, timeout_s, [&] {
    matched_publications();
    return liveliness().alive_count <= n;
  });
}

#define STMARRAY_DDS_INSTANTIATE_ENDPOINTS(MSG) \
  template class Topic<MSG>;                    \
  template class Writer<MSG>;                   \
  template class Reader<MSG>;

STMARRAY_DDS_INSTANTIATE_ENDPOINTS(NodeInfoMsg)
STMARRAY_DDS_INSTANTIATE_ENDPOINTS(JobCommandMsg)
STMARRAY_DDS_INSTANTIATE_ENDPOINTS(JobStatusMsg)
STMARRAY_DDS_INSTANTIATE_ENDPOINTS(ScanLineMsg)
STMARRAY_DDS_INSTANTIATE_ENDPOINTS(TelemetryMsg)
STMARRAY_DDS_INSTANTIATE_ENDPOINTS(LithoRecordMsg)

#undef STMARRAY_DDS_INSTANTIATE_ENDPOINTS

}  // namespace stmarray::dds
