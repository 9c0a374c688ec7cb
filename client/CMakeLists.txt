# The `qtraj` command line. `qtraj solve` runs the solver in-process (no DDS); `qtraj plot` runs
# plot/qtraj_plot.py (matplotlib) with python3.
add_executable(qtraj qtraj_main.cpp cli_solve.cpp cli_plot.cpp)
target_link_libraries(qtraj PRIVATE qtraj_task CLI11::CLI11)
target_compile_definitions(qtraj PRIVATE
  QTRAJ_PLOT_SCRIPT_SOURCE="${CMAKE_CURRENT_SOURCE_DIR}/plot/qtraj_plot.py")
install(TARGETS qtraj RUNTIME DESTINATION bin)
install(PROGRAMS plot/qtraj_plot.py DESTINATION share/qtraj)
include(${CMAKE_CURRENT_SOURCE_DIR}/client_lib.cmake OPTIONAL)
