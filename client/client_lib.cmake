# Included from client/CMakeLists.txt: the DDS client library and the `qtraj plan`, `status`
# and `mpc` subcommands, when the DDS service is built.
if(NOT TARGET qtraj_idl)
  return()
endif()
add_library(qtraj_client STATIC ${CMAKE_CURRENT_LIST_DIR}/qtraj_client.cpp)
target_include_directories(qtraj_client PUBLIC ${QTRAJ_SOURCE_DIR})
target_link_libraries(qtraj_client PRIVATE qtraj_idl PUBLIC Threads::Threads)

if(TARGET qtraj)
  target_sources(qtraj PRIVATE ${CMAKE_CURRENT_LIST_DIR}/cli_plan.cpp
    ${CMAKE_CURRENT_LIST_DIR}/cli_status.cpp ${CMAKE_CURRENT_LIST_DIR}/cli_mpc.cpp)
  target_link_libraries(qtraj PRIVATE qtraj_client qtraj_mpc)
  target_compile_definitions(qtraj PRIVATE QTRAJ_WITH_DDS_CLI=1)
endif()
