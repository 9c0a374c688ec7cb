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

# DDS Security over loopback (deploy/security/): a PKI made in a temporary directory, a secure
# server, and members, unauthenticated, foreign-CA, ungranted and forged-grant participants.
if(TARGET qtraj)
  add_test(NAME dds_security
    COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/dds_security_test.sh ${QTRAJ_SOURCE_DIR}
      $<TARGET_FILE:qtraj> $<TARGET_FILE:qtraj-server> $<TARGET_FILE:qtraj-worker>)
  set_tests_properties(dds_security PROPERTIES LABELS dds TIMEOUT 120)
endif()
