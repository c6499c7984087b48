// Return-if-error helpers for absl::Status / absl::StatusOr, the error type of every library that
// can meet bad input or fail on I/O (docs/architecture.md, "Errors in layers").
#pragma once

#include "absl/status/status.h"
#include "absl/status/statusor.h"

#define RGBD_CONCAT_INNER(a, b) a##b
#define RGBD_CONCAT(a, b) RGBD_CONCAT_INNER(a, b)

// RETURN_IF_ERROR(expr): evaluates an absl::Status expression and returns it when not OK.
#define RETURN_IF_ERROR(expr)                    \
  do {                                           \
    const ::absl::Status rgbd_status_ = (expr);  \
    if (!rgbd_status_.ok()) return rgbd_status_; \
  } while (0)

// ASSIGN_OR_RETURN(lhs, expr): evaluates an absl::StatusOr<T>; returns its status when not OK,
// otherwise moves the value into lhs (which may be a declaration, e.g. `auto x`).
#define ASSIGN_OR_RETURN(lhs, expr) \
  RGBD_ASSIGN_OR_RETURN_IMPL(RGBD_CONCAT(rgbd_statusor_, __LINE__), lhs, expr)
#define RGBD_ASSIGN_OR_RETURN_IMPL(tmp, lhs, expr) \
  auto tmp = (expr);                               \
  if (!tmp.ok()) return tmp.status();              \
  lhs = std::move(tmp).value()
