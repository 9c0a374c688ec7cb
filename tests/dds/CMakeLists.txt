# Integration tests of the DDS service over loopback: real qtraj-server and qtraj-worker
# processes, the client library, one DDS domain per test (QTRAJ_TEST_DOMAIN_BASE + index).
add_executable(test_dds_service test_dds_service.cpp)
target_link_libraries(test_dds_service PRIVATE qtraj_client qtraj_task qtraj_solver GTest::gtest GTest::gtest_main)
target_compile_definitions(test_dds_service PRIVATE QTRAJ_SOURCE_DIR="${QTRAJ_SOURCE_DIR}"
  QTRAJ_SERVER_PATH="$<TARGET_FILE:qtraj-server>" QTRAJ_WORKER_PATH="$<TARGET_FILE:qtraj-worker>")
add_dependencies(test_dds_service qtraj-server qtraj-worker)
gtest_discover_tests(test_dds_service DISCOVERY_TIMEOUT 60
  WORKING_DIRECTORY ${CMAKE_CURRENT_BINARY_DIR}
  PROPERTIES LABELS dds TIMEOUT 120 ENVIRONMENT
  "CYCLONEDDS_URI=file://${QTRAJ_SOURCE_DIR}/deploy/cyclonedds-loopback.xml")

# The paper's MPC past obstacles (examples/paper/quadrotor_mpc_obstacles.json): `qtraj mpc` in
# closed loop against a qtraj-server child process.
add_executable(test_paper_mpc test_paper_mpc.cpp)
target_link_libraries(test_paper_mpc PRIVATE GTest::gtest GTest::gtest_main Eigen3::Eigen nlohmann_json::nlohmann_json)
target_include_directories(test_paper_mpc PRIVATE ${QTRAJ_SOURCE_DIR})
target_compile_definitions(test_paper_mpc PRIVATE QTRAJ_SOURCE_DIR="${QTRAJ_SOURCE_DIR}"
  QTRAJ_SERVER_PATH="$<TARGET_FILE:qtraj-server>" QTRAJ_WORKER_PATH="$<TARGET_FILE:qtraj-worker>"
  QTRAJ_CLI_PATH="$<TARGET_FILE:qtraj>")
add_dependencies(test_paper_mpc qtraj-server qtraj-worker qtraj)
gtest_discover_tests(test_paper_mpc DISCOVERY_TIMEOUT 60
  WORKING_DIRECTORY ${CMAKE_CURRENT_BINARY_DIR}
  PROPERTIES LABELS dds TIMEOUT 120 ENVIRONMENT
  "CYCLONEDDS_URI=file://${QTRAJ_SOURCE_DIR}/deploy/cyclonedds-loopback.xml")
