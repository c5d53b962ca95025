# Provides the imported target stmarray::opencv (core + imgproc).
# Debian ships OpenCVConfig.cmake only in the large libopencv-dev meta package; the stitcher
# needs just core and imgproc, so fall back to locating those two parts directly.
find_package(OpenCV QUIET COMPONENTS core imgproc)
add_library(stmarray::opencv INTERFACE IMPORTED)
if(OpenCV_FOUND)
  target_link_libraries(stmarray::opencv INTERFACE ${OpenCV_LIBS})
  target_include_directories(stmarray::opencv INTERFACE ${OpenCV_INCLUDE_DIRS})
else()
  find_path(STMARRAY_OPENCV_INCLUDE opencv2/core.hpp PATH_SUFFIXES opencv4 REQUIRED)
  find_library(STMARRAY_OPENCV_CORE opencv_core REQUIRED)
  find_library(STMARRAY_OPENCV_IMGPROC opencv_imgproc REQUIRED)
  target_include_directories(stmarray::opencv INTERFACE ${STMARRAY_OPENCV_INCLUDE})
  target_link_libraries(stmarray::opencv INTERFACE ${STMARRAY_OPENCV_IMGPROC} ${STMARRAY_OPENCV_CORE})
  message(STATUS "OpenCV core+imgproc: ${STMARRAY_OPENCV_CORE}")
endif()
