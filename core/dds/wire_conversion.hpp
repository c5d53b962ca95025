#pragma once
// Conversion between the idlc-generated C structs (idl/stmarray.h) and the plain messages of
// messages.hpp. Internal to core/dds: only core/dds/*.cpp include this header.
//
// to_wire() does not copy: the C struct it fills points into the message's own strings and
// vectors (sequences with _release = false), plus a per-writer scratch for sequences of
// structs whose C layout differs from ours. The C struct is valid until the message or the
// scratch changes; dds_write serialises it before returning, so nothing is kept. Nothing is
// allocated that DDS would free, and nothing here frees DDS memory: received samples are
// copied out by from_wire() and their loans returned by the reader.

#include <vector>

#include "core/dds/messages.hpp"
#include "idl/stmarray.h"

namespace stmarray::dds::wire {

struct NoScratch {};

struct NodeInfoScratch {
  std::vector<stmarray_dds_Point2> tip_positions;
};
struct JobCommandScratch {
  std::vector<stmarray_dds_KeyValue> values;
};
struct LithoRecordScratch {
  std::vector<stmarray_dds_Point2> path;
};

void to_wire(const NodeInfoMsg& msg, stmarray_dds_NodeInfo& out, NodeInfoScratch& scratch);
void to_wire(const JobCommandMsg& msg, stmarray_dds_JobCommand& out, JobCommandScratch& scratch);
void to_wire(const JobStatusMsg& msg, stmarray_dds_JobStatus& out, NoScratch& scratch);
void to_wire(const ScanLineMsg& msg, stmarray_dds_ScanLine& out, NoScratch& scratch);
void to_wire(const TelemetryMsg& msg, stmarray_dds_Telemetry& out, NoScratch& scratch);
void to_wire(const LithoRecordMsg& msg, stmarray_dds_LithoRecord& out, LithoRecordScratch& scratch);

// Copy a received sample into `out` (reusing its capacity). Null strings (key-only samples
// carry no payload) become empty strings.
void from_wire(const stmarray_dds_NodeInfo& in, NodeInfoMsg& out);
void from_wire(const stmarray_dds_JobCommand& in, JobCommandMsg& out);
void from_wire(const stmarray_dds_JobStatus& in, JobStatusMsg& out);
void from_wire(const stmarray_dds_ScanLine& in, ScanLineMsg& out);
void from_wire(const stmarray_dds_Telemetry& in, TelemetryMsg& out);
void from_wire(const stmarray_dds_LithoRecord& in, LithoRecordMsg& out);

// Msg -> its C type, scratch type and topic descriptor.
template <class Msg>
struct Traits;

#define STMARRAY_DDS_WIRE_TRAITS(MSG, WIRE, SCRATCH)                           \
  template <>                                                                  \
  struct Traits<MSG> {                                                         \
    using wire_type = WIRE;                                                    \
    using scratch_type = SCRATCH;                                              \
    static const dds_topic_descriptor_t* descriptor() { return &WIRE##_desc; } \
  };

STMARRAY_DDS_WIRE_TRAITS(NodeInfoMsg, stmarray_dds_NodeInfo, NodeInfoScratch)
STMARRAY_DDS_WIRE_TRAITS(JobCommandMsg, stmarray_dds_JobCommand, JobCommandScratch)
STMARRAY_DDS_WIRE_TRAITS(JobStatusMsg, stmarray_dds_JobStatus, NoScratch)
STMARRAY_DDS_WIRE_TRAITS(ScanLineMsg, stmarray_dds_ScanLine, NoScratch)
STMARRAY_DDS_WIRE_TRAITS(TelemetryMsg, stmarray_dds_Telemetry, NoScratch)
STMARRAY_DDS_WIRE_TRAITS(LithoRecordMsg, stmarray_dds_LithoRecord, LithoRecordScratch)

#undef STMARRAY_DDS_WIRE_TRAITS

}  // namespace stmarray::dds::wire
