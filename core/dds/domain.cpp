#include "core/dds/domain.hpp"

#include <dds/dds.h>

#include <stdexcept>
#include <utility>

#include "core/dds/dds_error.hpp"

namespace stmarray::dds {

Domain::Domain(const LoopbackOptions& options)
    : Domain(options.local_domain_id.value_or(options.domain_id), loopback_config_xml(options)) {}

Domain::Domain(std::uint32_t domain_id, const std::string& config_xml)
    : domain_id_(domain_id), config_xml_(config_xml) {
  if (domain_id > kMaxDomainId) {
    throw std::invalid_argument("Domain id " + std::to_string(domain_id) + " must be in [0, " +
                                std::to_string(kMaxDomainId) + "]");
  }
  domain_ = dds_create_domain(domain_id, config_xml_.c_str());
  if (domain_ < 0) {
    throw DdsError("dds_create_domain(" + std::to_string(domain_id) + ")", domain_);
  }
  participant_ = dds_create_participant(domain_id, nullptr, nullptr);
  if (participant_ < 0) {
    const auto code = participant_;
    participant_ = 0;
    release();
    throw DdsError("dds_create_participant(" + std::to_string(domain_id) + ")", code);
  }
}

Domain::~Domain() { release(); }

Domain::Domain(Domain&& other) noexcept
    : domain_id_(other.domain_id_),
      config_xml_(std::move(other.config_xml_)),
      domain_(std::exchange(other.domain_, 0)),
      participant_(std::exchange(other.participant_, 0)) {}

Domain& Domain::operator=(Domain&& other) noexcept {
  if (this != &other) {
    release();
    domain_id_ = other.domain_id_;
    config_xml_ = std::move(other.config_xml_);
    domain_ = std::exchange(other.domain_, 0);
    participant_ = std::exchange(other.participant_, 0);
  }
  return *this;
}

void Domain::release() noexcept {
  // Deleting the domain deletes its participants and everything under them.
  if (domain_ > 0) dds_delete(domain_);
  domain_ = 0;
  participant_ = 0;
}

}  // namespace stmarray::dds
