# The task format: parse and validate task files (JSON), write trajectory files.
file(GLOB QTRAJ_TASK_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
if(NOT QTRAJ_TASK_SOURCES)
  return()
endif()
add_library(qtraj_task STATIC ${QTRAJ_TASK_SOURCES})
target_include_directories(qtraj_task PUBLIC ${QTRAJ_SOURCE_DIR})
target_link_libraries(qtraj_task PUBLIC qtraj_solver nlohmann_json::nlohmann_json)
