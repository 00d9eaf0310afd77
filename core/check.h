// HOLOCAP_CHECK: broken invariants only (style.md §6.3). Never for anything that input, config,
// hardware or build features can cause: those return a Status.
#pragma once

#include <source_location>
#include <string_view>

namespace holocap::internal {
[[noreturn]] void CheckFailed(std::string_view condition, std::string_view message,
                              const std::source_location& where);
}  // namespace holocap::internal

#define HOLOCAP_CHECK(condition)                                                      \
  do {                                                                                \
    if (!(condition))                                                                 \
      ::holocap::internal::CheckFailed(#condition, "", std::source_location::current()); \
  } while (0)

#define HOLOCAP_CHECK_MSG(condition, message)                                              \
  do {                                                                                     \
    if (!(condition))                                                                      \
      ::holocap::internal::CheckFailed(#condition, (message), std::source_location::current()); \
  } while (0)

// Aborts when `expr` (a Status) is not OK. For tests, benchmarks and set-up code whose failure is
// a bug.
#define HOLOCAP_CHECK_OK(expr)                                                                \
  do {                                                                                        \
    if (::holocap::Status holocap_check_status_ = (expr); !holocap_check_status_.ok())        \
      ::holocap::internal::CheckFailed(#expr, holocap_check_status_.ToString(),               \
                                       std::source_location::current());                      \
  } while (0)
