#pragma once
// Typed DDS endpoints over the plain messages of messages.hpp: Topic<Msg>, Writer<Msg>,
// Reader<Msg>. RAII over Cyclone's C API; the header itself is DDS-free (handles are int32),
// and the six message types are explicitly instantiated in endpoints.cpp.
//
//   Topic<Msg>(domain)        topic TopicTraits<Msg>::name, QoS from TopicTraits<Msg>::profile
//   Writer<Msg>(topic)        write(msg) -> WriteStatus; matched subscriptions; wait for acks
//   Reader<Msg>(topic)        take_all() -> std::vector<Msg>; wait_for_data(timeout);
//                             matched publications; liveliness of the matched writers
//
// Writers and readers take the QoS of their topic's profile with the topic's QosOptions unless
// given their own options (make_qos is the only place QoS is set). Timeouts are in seconds; a
// wait returns false when the timeout passes first. DDS failures throw DdsError; invalid
// messages throw std::invalid_argument before anything is sent.
//
// Threading: a Writer or Reader object is used by one thread at a time (a writer reuses one
// conversion scratch, so steady-state writes of flat messages allocate nothing); different
// endpoints may be used from different threads.
//
// Lifetime: destroy endpoints before their Domain; if the Domain goes first the endpoints'
// handles are already deleted and their destructors do nothing.

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "core/dds/domain.hpp"
#include "core/dds/messages.hpp"
#include "core/dds/qos_profiles.hpp"

namespace stmarray::dds {

template <class Msg>
struct TopicTraits;

template <>
struct TopicTraits<NodeInfoMsg> {
  static constexpr const char* name = "NodeInfo";
  static constexpr QosProfile profile = QosProfile::node_info;
};
template <>
struct TopicTraits<JobCommandMsg> {
  static constexpr const char* name = "JobCommand";
  static constexpr QosProfile profile = QosProfile::command;
};
template <>
struct TopicTraits<JobStatusMsg> {
  static constexpr const char* name = "JobStatus";
  static constexpr QosProfile profile = QosProfile::status;
};
template <>
struct TopicTraits<ScanLineMsg> {
  static constexpr const char* name = "ScanLine";
  static constexpr QosProfile profile = QosProfile::scan_line;
};
template <>
struct TopicTraits<TelemetryMsg> {
  static constexpr const char* name = "Telemetry";
  static constexpr QosProfile profile = QosProfile::telemetry;
};
template <>
struct TopicTraits<LithoRecordMsg> {
  static constexpr const char* name = "LithoRecord";
  static constexpr QosProfile profile = QosProfile::litho_record;
};

enum class WriteStatus : std::uint8_t {
  ok,
  timeout,  // a reliable reader stayed full for max_blocking_time_s; the sample was not sent
};

enum class InstanceState : std::uint8_t {
  alive,
  disposed,    // a writer disposed the instance (or was deleted with auto-dispose)
  no_writers,  // every writer of the instance unregistered or lost liveliness
};

struct MatchedStatus {
  std::int32_t current_count = 0;  // endpoints matched now
  std::int32_t total_count = 0;    // endpoints ever matched
};

struct LivelinessStatus {
  std::int32_t alive_count = 0;      // matched writers currently alive
  std::int32_t not_alive_count = 0;  // matched writers whose lease expired (still matched)
};

template <class Msg>
struct Sample {
  Msg data;                 // only the key fields are meaningful when !valid_data
  bool valid_data = false;  // false for an instance state change without data
  InstanceState instance_state = InstanceState::alive;
  std::int64_t source_time_ns = 0;  // writer's clock at write(), ns since the Unix epoch
  std::uint64_t publication = 0;    // the writer's instance handle (matched_publication_handles)
};

template <class Msg>
class Topic {
 public:
  explicit Topic(const Domain& domain, const QosOptions& options = {});
  Topic(const Domain& domain, std::string name, const QosOptions& options = {});
  ~Topic();
  Topic(const Topic&) = delete;
  Topic& operator=(const Topic&) = delete;
  Topic(Topic&& other) noexcept;
  Topic& operator=(Topic&& other) noexcept;

  const std::string& name() const noexcept { return name_; }
  const QosOptions& qos_options() const noexcept { return options_; }
  EntityHandle handle() const noexcept { return topic_; }
  EntityHandle participant() const noexcept { return participant_; }

 private:
  std::string name_;
  QosOptions options_;
  EntityHandle participant_ = 0;
  EntityHandle topic_ = 0;
};

template <class Msg>
class Writer {
 public:
  explicit Writer(const Topic<Msg>& topic);
  Writer(const Topic<Msg>& topic, const QosOptions& options);
  ~Writer();
  Writer(const Writer&) = delete;
  Writer& operator=(const Writer&) = delete;
  Writer(Writer&& other) noexcept;
  Writer& operator=(Writer&& other) noexcept;

  // Validates and publishes msg. Reliable profiles may block up to max_blocking_time_s.
  [[nodiscard]] WriteStatus write(const Msg& msg);
  // End this writer's interest in msg's instance (only the key fields are used); frees the
  // instance on both sides once all is taken. With DDS's default auto-dispose readers see the
  // instance disposed; they see no_writers when a writer's liveliness is lost.
  void unregister_instance(const Msg& key);
  // Mark msg's instance disposed (readers see InstanceState::disposed).
  void dispose(const Msg& key);
  // Deletes the writer now (readers see it unmatched); nothing may be written after.
  void close() noexcept { release(); }

  MatchedStatus matched_subscriptions() const;
  bool wait_for_subscriptions(std::int32_t at_least, double timeout_s) const;
  // True when every matched reliable reader acknowledged everything written so far.
  bool wait_for_acks(double timeout_s) const;

  EntityHandle handle() const noexcept { return writer_; }

 private:
  struct Scratch;
  void release() noexcept;

  EntityHandle writer_ = 0;
  EntityHandle status_waitset_ = 0;
  std::unique_ptr<Scratch> scratch_;
};

template <class Msg>
class Reader {
 public:
  explicit Reader(const Topic<Msg>& topic);
  Reader(const Topic<Msg>& topic, const QosOptions& options);
  ~Reader();
  Reader(const Reader&) = delete;
  Reader& operator=(const Reader&) = delete;
  Reader(Reader&& other) noexcept;
  Reader& operator=(Reader&& other) noexcept;

  // Takes everything available; appends the samples with data to `out` (in the reader's
  // order: per instance in write order) and returns how many it appended. Instance state
  // changes without data are consumed and dropped; use take_samples() to see them.
  std::size_t take_all(std::vector<Msg>& out);
  std::vector<Msg> take_all();
  // Takes everything available, including instance state changes; returns how many appended.
  std::size_t take_samples(std::vector<Sample<Msg>>& out);

  // True as soon as something can be taken (data or an instance state change).
  bool wait_for_data(double timeout_s) const;

  MatchedStatus matched_publications() const;
  // The instance handles of the writers matched now (Sample::publication names one of them).
  std::vector<std::uint64_t> matched_publication_handles() const;
  bool wait_for_publications(std::int32_t at_least, double timeout_s) const;
  LivelinessStatus liveliness() const;
  bool wait_for_alive_writers_at_least(std::int32_t n, double timeout_s) const;
  bool wait_for_alive_writers_at_most(std::int32_t n, double timeout_s) const;

  EntityHandle handle() const noexcept { return reader_; }

 private:
  void release() noexcept;

  EntityHandle reader_ = 0;
  EntityHandle read_condition_ = 0;
  EntityHandle data_waitset_ = 0;
  EntityHandle status_waitset_ = 0;
};

#define STMARRAY_DDS_DECLARE_ENDPOINTS(MSG) \
  extern template class Topic<MSG>;         \
  extern template class Writer<MSG>;        \
  extern template class Reader<MSG>;

STMARRAY_DDS_DECLARE_ENDPOINTS(NodeInfoMsg)
STMARRAY_DDS_DECLARE_ENDPOINTS(JobCommandMsg)
STMARRAY_DDS_DECLARE_ENDPOINTS(JobStatusMsg)
STMARRAY_DDS_DECLARE_ENDPOINTS(ScanLineMsg)
STMARRAY_DDS_DECLARE_ENDPOINTS(TelemetryMsg)
STMARRAY_DDS_DECLARE_ENDPOINTS(LithoRecordMsg)

#undef STMARRAY_DDS_DECLARE_ENDPOINTS

}  // namespace stmarray::dds
