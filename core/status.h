// Status and Result<T>: expected failures as values (style.md §6), Draco's pattern plus the
// [[nodiscard]] it lacks.
//
// Example usage:
//   Result<Config> config = Config::Load("configs/pipeline/default.yaml");
//   if (!config.ok()) return config.status();
//   HOLOCAP_ASSIGN_OR_RETURN(DepthImage depth, ReadDepthPng(path, 0.001));
#pragma once

#include <optional>
#include <string>
#include <string_view>
#include <utility>
#include <variant>

namespace holocap {

enum class StatusCode {
  kOk = 0,
  kInvalidArgument,   // bad user input: a file, a config value, an option
  kNotFound,          // a file, device, sensor or key that does not exist
  kUnavailable,       // a device or peer that is there but not answering
  kDeadlineExceeded,  // a timeout
  kDeviceError,       // OpenCL (or camera driver) failure
  kDataLoss,          // truncated or corrupt data, a failed write
  kResourceExhausted, // a bounded pool or queue is full (brick pool, device memory)
  kInternal,          // a bug: should not happen
};

// "kInvalidArgument" → "invalid argument".
std::string_view StatusCodeName(StatusCode code);

class [[nodiscard]] Status {
 public:
  Status() = default;
  Status(StatusCode code, std::string message) : code_(code), message_(std::move(message)) {}

  static Status Ok() { return Status(); }

  bool ok() const { return code_ == StatusCode::kOk; }
  StatusCode code() const { return code_; }
  const std::string& message() const { return message_; }

  // "invalid argument: rig.yaml:12: key 'K' ...".
  std::string ToString() const;

  // Returns a copy whose message is "<context>: <message>".
  Status WithContext(std::string_view context) const;

  // Marks a status as deliberately ignored.
  void IgnoreError() const {}

 private:
  StatusCode code_ = StatusCode::kOk;
  std::string message_;
};

inline Status OkStatus() { return Status(); }
inline Status InvalidArgumentError(std::string m) { return {StatusCode::kInvalidArgument, std::move(m)}; }
inline Status NotFoundError(std::string m) { return {StatusCode::kNotFound, std::move(m)}; }
inline Status UnavailableError(std::string m) { return {StatusCode::kUnavailable, std::move(m)}; }
inline Status DeadlineExceededError(std::string m) { return {StatusCode::kDeadlineExceeded, std::move(m)}; }
inline Status DeviceError(std::string m) { return {StatusCode::kDeviceError, std::move(m)}; }
inline Status DataLossError(std::string m) { return {StatusCode::kDataLoss, std::move(m)}; }
inline Status ResourceExhaustedError(std::string m) { return {StatusCode::kResourceExhausted, std::move(m)}; }
inline Status InternalError(std::string m) { return {StatusCode::kInternal, std::move(m)}; }

// A value of type T, or the Status that explains why there is none.
template <class T>
class [[nodiscard]] Result {
 public:
  Result(T value) : value_(std::move(value)) {}                          // NOLINT: implicit
  Result(Status status) : status_(std::move(status)) {                   // NOLINT: implicit
    if (status_.ok()) status_ = InternalError("Result constructed from an OK status without a value");
  }

  bool ok() const { return value_.has_value(); }
  const Status& status() const { return status_; }

  // Precondition: ok(). Calling these on an error aborts with the error's text.
  const T& value() const& { CheckOk(); return *value_; }
  T& value() & { CheckOk(); return *value_; }
  T&& value() && { CheckOk(); return std::move(*value_); }
  const T& operator*() const& { return value(); }
  T& operator*() & { return value(); }
  const T* operator->() const { return &value(); }
  T* operator->() { return &value(); }

  T value_or(T fallback) const& { return ok() ? *value_ : std::move(fallback); }

 private:
  void CheckOk() const;
  Status status_;
  std::optional<T> value_;
};

namespace internal {
[[noreturn]] void DieOnBadResultAccess(const Status& status);
}  // namespace internal

template <class T>
void Result<T>::CheckOk() const {
  if (!value_.has_value()) internal::DieOnBadResultAccess(status_);
}

}  // namespace holocap

#define HOLOCAP_STATUS_CONCAT_INNER(a, b) a##b
#define HOLOCAP_STATUS_CONCAT(a, b) HOLOCAP_STATUS_CONCAT_INNER(a, b)

// Returns from the calling function when `expr` (a Status) is not OK.
#define HOLOCAP_RETURN_IF_ERROR(expr)                              \
  do {                                                             \
    if (::holocap::Status holocap_status_ = (expr); !holocap_status_.ok()) \
      return holocap_status_;                                      \
  } while (0)

// `lhs` = the value of `rexpr` (a Result<T>), or returns its Status from the calling function.
#define HOLOCAP_ASSIGN_OR_RETURN(lhs, rexpr) \
  HOLOCAP_ASSIGN_OR_RETURN_IMPL(HOLOCAP_STATUS_CONCAT(holocap_result_, __LINE__), lhs, rexpr)
#define HOLOCAP_ASSIGN_OR_RETURN_IMPL(result, lhs, rexpr) \
  auto result = (rexpr);                                  \
  if (!result.ok()) return result.status();               \
  lhs = std::move(result).value()
