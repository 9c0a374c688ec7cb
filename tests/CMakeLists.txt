# One executable per tests/test_*.cpp, registered with CTest through gtest_discover_tests.
find_package(GTest REQUIRED)
include(GoogleTest)
file(GLOB QTRAJ_TEST_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/test_*.cpp)
foreach(src ${QTRAJ_TEST_SOURCES})
  get_filename_component(name ${src} NAME_WE)
  add_executable(${name} ${src})
  target_link_libraries(${name} PRIVATE qtraj_task qtraj_solver GTest::gtest GTest::gtest_main)
  target_compile_definitions(${name} PRIVATE QTRAJ_SOURCE_DIR="${QTRAJ_SOURCE_DIR}")
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60 PROPERTIES ENVIRONMENT
    "CYCLONEDDS_URI=file://${QTRAJ_SOURCE_DIR}/deploy/cyclonedds-loopback.xml")
endforeach()
if(QTRAJ_WITH_DDS AND EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/dds/CMakeLists.txt)
  add_subdirectory(dds)
endif()
# The fuzz targets' corpora replayed through their entry points (tests/fuzz).
add_subdirectory(fuzz)
# Deployment: cmake --install into a staging prefix, and a LAN in network namespaces.
if(QTRAJ_WITH_DDS AND EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/deploy/CMakeLists.txt)
  add_subdirectory(deploy)
endif()

# test_aerial_manipulator: KDL as the independent reference, the URDF read again with urdfdom.
if(TARGET test_aerial_manipulator)
  find_package(orocos_kdl REQUIRED)
  target_include_directories(test_aerial_manipulator PRIVATE ${orocos_kdl_INCLUDE_DIRS})
  target_link_libraries(test_aerial_manipulator PRIVATE ${orocos_kdl_LIBRARIES} PkgConfig::URDFDOM)
endif()

# test_worker_protocol: the server <-> worker pipe frames (server/worker_protocol.cpp, no DDS).
if(TARGET test_worker_protocol)
  target_sources(test_worker_protocol PRIVATE ${QTRAJ_SOURCE_DIR}/server/worker_protocol.cpp)
  target_include_directories(test_worker_protocol PRIVATE ${QTRAJ_SOURCE_DIR})
endif()

# qtraj plot (a shell test of the command line)
if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/plot/CMakeLists.txt)
  add_subdirectory(plot)
endif()

# Fast DDS 2.9 interoperability (tests/interop/fastdds): only with Fast DDS, Fast CDR and fastddsgen.
if(QTRAJ_WITH_DDS AND TARGET qtraj AND EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/interop/fastdds/CMakeLists.txt)
  find_package(fastcdr QUIET)
  find_package(fastrtps QUIET)
  find_program(QTRAJ_FASTDDSGEN fastddsgen)
  if(fastcdr_FOUND AND fastrtps_FOUND AND QTRAJ_FASTDDSGEN)
    add_subdirectory(interop/fastdds)
  else()
    message(STATUS "Fast DDS interop test (tests/interop/fastdds) not built: it needs libfastrtps-dev, "
      "libfastcdr-dev and fastddsgen (scripts/setup.sh installs them)")
  endif()
endif()

# test_mpc_rti: the MPC session's real-time iteration split (server/mpc_session.cpp, no DDS).
if(TARGET test_mpc_rti)
  target_sources(test_mpc_rti PRIVATE ${QTRAJ_SOURCE_DIR}/server/mpc_session.cpp)
endif()
