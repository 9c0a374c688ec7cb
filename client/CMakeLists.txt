# The `qtraj` command line. `qtraj solve` runs the solver in-process (no DDS).
add_executable(qtraj qtraj_main.cpp cli_solve.cpp)
target_link_libraries(qtraj PRIVATE qtraj_task CLI11::CLI11)
install(TARGETS qtraj RUNTIME DESTINATION bin)
include(${CMAKE_CURRENT_SOURCE_DIR}/client_lib.cmake OPTIONAL)
