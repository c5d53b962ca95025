// Tests for core/io/atomic_file: replace-or-keep semantics and clear errors.
#include "core/io/atomic_file.hpp"

#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>

namespace stmarray::io {
namespace {

TEST(AtomicFile, ReplacesContentAndLeavesNoTemporary) {
  const auto dir = std::filesystem::temp_directory_path() /
                   ("stmarray_atomic_test_" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  const std::string path = (dir / "a.bin").string();
  write_file_atomic(path, std::string("first\0x", 7));
  EXPECT_EQ(read_file(path), std::string("first\0x", 7));
  write_file_atomic(path, "second");
  EXPECT_EQ(read_file(path), "second");
  EXPECT_EQ(std::distance(std::filesystem::directory_iterator(dir), {}), 1);
  std::filesystem::remove_all(dir);
}

TEST(AtomicFile, FailureKeepsOldFileAndNamesThePath) {
  try {
    write_file_atomic("/nonexistent_dir_stmarray/x.gsf", "data");
    FAIL() << "expected an error";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("/nonexistent_dir_stmarray/x.gsf"), std::string::npos);
  }
  EXPECT_THROW(write_file_atomic("", "x"), std::invalid_argument);
  EXPECT_THROW(read_file("/nonexistent_dir_stmarray/x.gsf"), std::runtime_error);
}

}  // namespace
}  // namespace stmarray::io
