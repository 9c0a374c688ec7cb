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

# Confinement and limits of the server (files, reused ids, fairness, oversized output, drain).
add_executable(test_dds_limits test_dds_limits.cpp)
target_link_libraries(test_dds_limits PRIVATE qtraj_client qtraj_idl qtraj_task qtraj_solver GTest::gtest GTest::gtest_main)
target_compile_definitions(test_dds_limits PRIVATE QTRAJ_SOURCE_DIR="${QTRAJ_SOURCE_DIR}"
  QTRAJ_SERVER_PATH="$<TARGET_FILE:qtraj-server>" QTRAJ_WORKER_PATH="$<TARGET_FILE:qtraj-worker>")
add_dependencies(test_dds_limits qtraj-server qtraj-worker)
gtest_discover_tests(test_dds_limits DISCOVERY_TIMEOUT 60
  WORKING_DIRECTORY ${CMAKE_CURRENT_BINARY_DIR}
  PROPERTIES LABELS dds TIMEOUT 120 ENVIRONMENT
  "CYCLONEDDS_URI=file://${QTRAJ_SOURCE_DIR}/deploy/cyclonedds-loopback.xml")
