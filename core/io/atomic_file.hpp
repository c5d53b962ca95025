// atomic_file.hpp — write a whole file so that readers never see it half-written.
//
// Equation: none; the guarantee is  file(path) ∈ {old content, new content}  at every instant.
// Method: the bytes go to "<path>.tmp.<pid>.<counter>" in the same directory, are flushed, and the
// temporary is renamed onto <path> (rename(2) is atomic within one file system). On any failure
// the temporary is removed and std::runtime_error says which path and why.
// Inputs: path (UTF-8), bytes. Output: the file. Not a hot path; allocates.
#pragma once

#include <string>
#include <string_view>

namespace stmarray::io {

// Writes `bytes` to `path` atomically (temp file + rename). Throws std::runtime_error on I/O
// failure and std::invalid_argument for an empty path.
void write_file_atomic(const std::string& path, std::string_view bytes);

// Reads a whole file. Throws std::runtime_error naming the path if it cannot be opened or read.
std::string read_file(const std::string& path);

}  // namespace stmarray::io
