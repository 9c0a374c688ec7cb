# The method: integrators, transcription, Ipopt adapter. Knows models only through their interface.
file(GLOB QTRAJ_SOLVER_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
add_library(qtraj_solver STATIC ${QTRAJ_SOLVER_SOURCES})
target_include_directories(qtraj_solver PUBLIC ${QTRAJ_SOURCE_DIR})
target_link_libraries(qtraj_solver PUBLIC qtraj_models Eigen3::Eigen PkgConfig::IPOPT
  SUNDIALS::cvodes SUNDIALS::arkode SUNDIALS::nvecserial SUNDIALS::sunlinsoldense
  SUNDIALS::sunmatrixdense Threads::Threads)
