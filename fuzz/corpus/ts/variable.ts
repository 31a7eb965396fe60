# a comment

@problemName Demo
@TIMESTAMPS false
@missing true
@univariate false
@dimensions 2
@equalLength false
@classLabel true up down
@data
1,2,3:4,?,6:up
# c
7,8:9:down

NaN, 1.5 : 2,3,-4e-1,5 :up
