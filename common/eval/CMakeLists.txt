rgbd_library(rgbd_eval SOURCES trajectory_eval.cc DEPS rgbd_dataset nlohmann_json::nlohmann_json)
rgbd_test(trajectory_eval_test SOURCES trajectory_eval_test.cc DEPS rgbd_eval)
