// The IDL's generated types carry XTypes type information, so a program that never saw our
// IDL can discover a topic, fetch its type over the type-lookup service and read it. The
// "tool" here uses only the raw C API and builtin topics, as the Python cyclonedds CLI does.

#include <dds/dds.h>
#include <gtest/gtest.h>

#include <cstring>
#include <string>

#include "core/dds/domain.hpp"
#include "core/dds/endpoints.hpp"
#include "tests/dds/dds_test_support.hpp"
#include "tests/dds/sample_messages.hpp"

namespace stmarray::dds {
namespace {

using test::now_s;
using test::test_loopback;

template <class Msg>
bool has_type_information(const Domain& domain) {
  Topic<Msg> topic(domain);
  dds_typeinfo_t* info = nullptr;
  const dds_return_t rc = dds_get_typeinfo(topic.handle(), &info);
  if (rc == DDS_RETCODE_OK) dds_free_typeinfo(info);
  return rc == DDS_RETCODE_OK && info != nullptr;
}

TEST(StmarrayIdl, EveryTopicCarriesTypeInformation) {
  Domain domain(test_loopback());
  EXPECT_TRUE(has_type_information<NodeInfoMsg>(domain));
  EXPECT_TRUE(has_type_information<JobCommandMsg>(domain));
  EXPECT_TRUE(has_type_information<JobStatusMsg>(domain));
  EXPECT_TRUE(has_type_information<ScanLineMsg>(domain));
  EXPECT_TRUE(has_type_information<TelemetryMsg>(domain));
  EXPECT_TRUE(has_type_information<LithoRecordMsg>(domain));
}

// Looks up `topic_name` among discovered publications and builds its descriptor remotely.
dds_topic_descriptor_t* discover_descriptor(dds_entity_t participant, const char* topic_name,
                                            double timeout_s) {
  const dds_entity_t pubs =
      dds_create_reader(participant, DDS_BUILTIN_TOPIC_DCPSPUBLICATION, nullptr, nullptr);
  if (pubs < 0) return nullptr;
  dds_topic_descriptor_t* descriptor = nullptr;
  const double deadline = now_s() + timeout_s;
  while (descriptor == nullptr && now_s() < deadline) {
    void* buffer[16] = {nullptr};
    dds_sample_info_t info[16];
    const int n = dds_take(pubs, buffer, info, 16, 16);
    for (int i = 0; i < n && descriptor == nullptr; ++i) {
      auto* endpoint = static_cast<dds_builtintopic_endpoint_t*>(buffer[i]);
      if (!info[i].valid_data || std::strcmp(endpoint->topic_name, topic_name) != 0) continue;
      const dds_typeinfo_t* type_info = nullptr;
      if (dds_builtintopic_get_endpoint_type_info(endpoint, &type_info) == DDS_RETCODE_OK &&
          type_info != nullptr) {
        dds_create_topic_descriptor(DDS_FIND_SCOPE_GLOBAL, participant, type_info, DDS_SECS(5),
                                    &descriptor);
      }
    }
    if (n > 0) dds_return_loan(pubs, buffer, n);
    if (descriptor == nullptr) dds_sleepfor(DDS_MSECS(20));
  }
  dds_delete(pubs);
  return descriptor;
}

TEST(StmarrayIdl, AToolWithoutOurTypesResolvesAndReadsScanLines) {
  Domain node(test_loopback(1));
  Topic<ScanLineMsg> topic(node);
  Writer<ScanLineMsg> writer(topic);
  test::MessageFactory factory(77);
  const ScanLineMsg line = factory.scan_line("job-tool", 3, 0, 9, ScanDirection::forward, 32);

  Domain tool(test_loopback(0));
  dds_topic_descriptor_t* descriptor = discover_descriptor(tool.participant(), "ScanLine", 10.0);
  ASSERT_NE(descriptor, nullptr) << "type not resolved over type lookup";
  EXPECT_STREQ(descriptor->m_typename, "stmarray::dds::ScanLine");
  EXPECT_EQ(descriptor->m_nkeys, 4u);  // job_id, tip_id, line, direction

  // Read with the discovered descriptor and the tool's own (default, volatile) QoS.
  dds_qos_t* qos = dds_create_qos();
  dds_qset_reliability(qos, DDS_RELIABILITY_RELIABLE, DDS_SECS(1));
  const dds_entity_t tool_topic =
      dds_create_topic(tool.participant(), descriptor, "ScanLine", nullptr, nullptr);
  ASSERT_GT(tool_topic, 0);
  const dds_entity_t reader = dds_create_reader(tool.participant(), tool_topic, qos, nullptr);
  dds_delete_qos(qos);
  ASSERT_GT(reader, 0);
  ASSERT_TRUE(writer.wait_for_subscriptions(1, 10.0));

  std::string job_id;
  const double deadline = now_s() + 10.0;
  while (job_id.empty() && now_s() < deadline) {
    ASSERT_EQ(writer.write(line), WriteStatus::ok);
    dds_sleepfor(DDS_MSECS(50));
    void* buffer[1] = {nullptr};
    dds_sample_info_t info[1];
    const int n = dds_take(reader, buffer, info, 1, 1);
    if (n > 0 && info[0].valid_data) {
      job_id = *static_cast<char**>(buffer[0]);  // the first member is the string job_id
    }
    if (n > 0) dds_return_loan(reader, buffer, n);
  }
  EXPECT_EQ(job_id, "job-tool");
  dds_delete(reader);
  dds_delete(tool_topic);
  dds_delete_topic_descriptor(descriptor);
}

}  // namespace
}  // namespace stmarray::dds
