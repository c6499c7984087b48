// The server's SQLite schema as numbered migrations (PRAGMA user_version = how many are applied).
// Never edit an applied migration: append a new one.
#pragma once

#include <string>
#include <vector>

namespace rgbd::server {

// Every migration of the server database, oldest first.
const std::vector<std::string>& ServerMigrations();

}  // namespace rgbd::server
