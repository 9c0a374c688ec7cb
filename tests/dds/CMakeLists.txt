# Integration tests of the DDS service over loopback: real qtraj-server and qtraj-worker
# processes, the client library, one DDS domain per test (QTRAJ_TEST_DOMAIN_BASE + index).
# qtraj_dds_test(NAME TIMEOUT LIBS...): a GoogleTest program that starts qtraj-server (and its
# qtraj-worker processes) as children, one ctest per test, label dds, loopback Cyclone config.
function(qtraj_dds_test name timeout)
  add_executable(${name} ${name}.cpp)
  target_link_libraries(${name} PRIVATE ${ARGN} GTest::gtest GTest::gtest_main)
  target_compile_definitions(${name} PRIVATE QTRAJ_SOURCE_DIR="${QTRAJ_SOURCE_DIR}"
    QTRAJ_SERVER_PATH="$<TARGET_FILE:qtraj-server>" QTRAJ_WORKER_PATH="$<TARGET_FILE:qtraj-worker>")
  add_dependencies(${name} qtraj-server qtraj-worker)
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60
    WORKING_DIRECTORY ${CMAKE_CURRENT_BINARY_DIR}
    PROPERTIES LABELS dds TIMEOUT ${timeout} ENVIRONMENT
    "CYCLONEDDS_URI=file://${QTRAJ_SOURCE_DIR}/deploy/cyclonedds-loopback.xml")
endfunction()

qtraj_dds_test(test_dds_service 120 qtraj_client qtraj_idl qtraj_task qtraj_solver)

# Fleet separation through one server.
qtraj_dds_test(test_dds_fleet 180 qtraj_client qtraj_task qtraj_solver)

# Per-fleet DDS partitions through one server (docs/service.md, "Partitions").
qtraj_dds_test(test_dds_partitions 120 qtraj_client qtraj_idl nlohmann_json::nlohmann_json)

# kill -9 of workers and of a server mid-solve with two servers: lost 0, duplicated 0, the
# failover time printed (the fault table of the README's Reliability section).
qtraj_dds_test(test_dds_failover 180 qtraj_client nlohmann_json::nlohmann_json)

# The contract's mapping pieces without a server (check figures, statuses, key, string helpers,
# requests to Jobs).
add_executable(test_contract_mapping test_contract_mapping.cpp ${QTRAJ_SOURCE_DIR}/server/check_figures.cpp
  ${QTRAJ_SOURCE_DIR}/server/request_mapping.cpp)
target_link_libraries(test_contract_mapping PRIVATE qtraj_idl nlohmann_json::nlohmann_json GTest::gtest GTest::gtest_main)
gtest_discover_tests(test_contract_mapping DISCOVERY_TIMEOUT 60 PROPERTIES LABELS dds)

# The ROS 2 .msg files (idl/ros2/qtraj/msg) describe the same fields as idl/qtraj.idl, and
# Cyclone's MaxSampleSize stays above the server's payload limits (idl/qtraj_dds.hpp).
find_package(Python3 COMPONENTS Interpreter)
if(Python3_Interpreter_FOUND)
  add_test(NAME contract_ros2_msgs_match_idl
    COMMAND Python3::Interpreter ${QTRAJ_SOURCE_DIR}/tests/contract/check_contract.py ${QTRAJ_SOURCE_DIR})
  add_test(NAME contract_check_detects_a_missing_field
    COMMAND Python3::Interpreter ${QTRAJ_SOURCE_DIR}/tests/contract/check_contract.py --self-test ${QTRAJ_SOURCE_DIR})
  set_tests_properties(contract_ros2_msgs_match_idl contract_check_detects_a_missing_field PROPERTIES LABELS dds)
endif()

# Confinement and limits of the server (files, reused ids, fairness, oversized output, drain).
qtraj_dds_test(test_dds_limits 120 qtraj_client qtraj_idl qtraj_task qtraj_solver)

# DDS Security over loopback (deploy/security/): a PKI made in a temporary directory, a secure
# server, and members, unauthenticated, foreign-CA, ungranted and forged-grant participants.
if(TARGET qtraj)
  add_test(NAME dds_security
    COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/dds_security_test.sh ${QTRAJ_SOURCE_DIR}
      $<TARGET_FILE:qtraj> $<TARGET_FILE:qtraj-server> $<TARGET_FILE:qtraj-worker>)
  set_tests_properties(dds_security PROPERTIES LABELS dds TIMEOUT 120)
endif()

# Per-fleet partitions under DDS Security: grants limited to one fleet's partition (deploy/security/).
add_executable(dds_sniff dds_sniff.cpp)
target_link_libraries(dds_sniff PRIVATE qtraj_idl)
if(TARGET qtraj)
  add_test(NAME dds_partitions_security
    COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/dds_partitions_security_test.sh ${QTRAJ_SOURCE_DIR}
      $<TARGET_FILE:qtraj> $<TARGET_FILE:qtraj-server> $<TARGET_FILE:qtraj-worker> $<TARGET_FILE:dds_sniff>)
  set_tests_properties(dds_partitions_security PROPERTIES LABELS dds TIMEOUT 150)
endif()

# Timing under loss (bench/mpc_loss_sweep.sh): MPC updates through 0/5/20/40 % packet loss and
# 5 % duplication in network namespaces of its own; asserts every update answered and none
# duplicated to the user (the latencies are printed, not asserted). Needs root (exit 77: skipped).
if(QTRAJ_BUILD_BENCH AND EXISTS ${QTRAJ_SOURCE_DIR}/bench/dds_mpc_loss.cpp)
  add_test(NAME dds_mpc_loss_sweep
    COMMAND bash ${QTRAJ_SOURCE_DIR}/bench/mpc_loss_sweep.sh $<TARGET_FILE:bench_dds_mpc_loss>
      --updates 30 --dup 5 --timeout 10 --check)
  set_tests_properties(dds_mpc_loss_sweep PROPERTIES LABELS dds TIMEOUT 180 SKIP_RETURN_CODE 77)
endif()

# deploy/fastdds-profile.xml sets the QoS the code sets, for every topic, over loopback only.
add_test(NAME fastdds_profile COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/fastdds_profile_test.sh ${QTRAJ_SOURCE_DIR})
set_tests_properties(fastdds_profile PROPERTIES LABELS dds TIMEOUT 30)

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
