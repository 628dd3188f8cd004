# Building against the ROS 2 Jazzy wheels from PyPI (the Makefile passes this file as
# CMAKE_PROJECT_INCLUDE); a ROS 2 installed from Debian packages or source needs none of it.
#
# The wheels' exported <package>__rosidl_generator_py targets carry the Python and numpy
# include folders of the host that built them (/opt/python/cp311-cp311/...), and CMake refuses
# to generate against an imported target whose include folder does not exist. Once the
# project's top directory is configured, each such missing folder is replaced by the one of
# the interpreter the build runs (Python3_EXECUTABLE, the venv's): its base Python's headers
# (a venv has none of its own) and the venv's numpy.
include_guard(GLOBAL)
if(CMAKE_VERSION VERSION_LESS 3.19)
  message(FATAL_ERROR "jazzy_wheels.cmake needs CMake 3.19 or newer (cmake_language DEFER)")
endif()

function(jazzy_wheels_use_local_python_includes)
  find_package(Python3 REQUIRED COMPONENTS Interpreter Development.Module NumPy)
  get_directory_property(targets DIRECTORY "${CMAKE_SOURCE_DIR}" IMPORTED_TARGETS)
  set(moved "")
  foreach(target IN LISTS targets)
    get_target_property(dirs ${target} INTERFACE_INCLUDE_DIRECTORIES)
    if(NOT dirs)
      continue()
    endif()
    set(local_dirs "")
    foreach(dir IN LISTS dirs)
      if(EXISTS "${dir}")
        list(APPEND local_dirs "${dir}")
      elseif(dir MATCHES "/include/python3\\.[0-9]+$")
        list(APPEND local_dirs ${Python3_INCLUDE_DIRS})
      elseif(dir MATCHES "/numpy/(_core|core)/include$")
        list(APPEND local_dirs ${Python3_NumPy_INCLUDE_DIRS})
      else()
        list(APPEND local_dirs "${dir}")
      endif()
    endforeach()
    if(NOT local_dirs STREQUAL dirs)
      list(REMOVE_DUPLICATES local_dirs)
      set_target_properties(${target} PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "${local_dirs}")
      list(APPEND moved ${target})
    endif()
  endforeach()
  list(LENGTH moved count)
  message(STATUS "jazzy_wheels: Python and numpy include folders of ${count} imported targets "
    "set to ${Python3_INCLUDE_DIRS};${Python3_NumPy_INCLUDE_DIRS}")
endfunction()

cmake_language(DEFER DIRECTORY "${CMAKE_SOURCE_DIR}" CALL jazzy_wheels_use_local_python_includes)
